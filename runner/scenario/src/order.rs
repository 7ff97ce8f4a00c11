//! The order a script wrote each map literal's keys in. A Rhai map sorts its keys, so
//! `sweep_grid(#{tunnel_speed: …, gain_scale: …})` would vary the names alphabetically; the
//! parsed script still has them as written, and this reads them from it.

use rhai::{ASTNode, Expr, Position};
use std::collections::{BTreeSet, HashMap};

/// The map literals of one script: by the call each is written in (the calls named when
/// collected), and all of them by their set of keys.
#[derive(Debug, Default)]
pub(crate) struct MapOrders {
    at_call: HashMap<(usize, usize), Vec<String>>,
    literals: Vec<Vec<String>>,
}

fn keys_of(e: &Expr) -> Option<Vec<String>> {
    match e {
        Expr::Map(m, _) => Some(m.0.iter().map(|(k, _)| k.name.to_string()).collect()),
        _ => None,
    }
}

fn place(p: Position) -> Option<(usize, usize)> {
    Some((p.line()?, p.position()?))
}

impl MapOrders {
    /// Every map literal of `ast` (compiled without optimisation, which would fold a
    /// constant literal into a sorted map), and those given as the first argument of a
    /// call to one of `calls`, by the call's place.
    pub(crate) fn of(ast: &rhai::AST, calls: &[&str]) -> Self {
        let mut orders = Self::default();
        ast.walk(&mut |path: &[ASTNode]| {
            if let Some(ASTNode::Expr(e)) = path.last() {
                if let Some(keys) = keys_of(e) {
                    orders.literals.push(keys);
                } else if let Expr::FnCall(call, pos) = e
                    && calls.contains(&call.name.as_str())
                    && let (Some(keys), Some(at)) = (call.args.first().and_then(keys_of), place(*pos))
                {
                    orders.at_call.insert(at, keys);
                }
            }
            true
        });
        orders
    }

    /// The order the script wrote `keys` in: the literal written in the call at `call`, else
    /// the one literal order with exactly these keys; `None` when the map was not written in
    /// this script or was written in more than one order.
    pub(crate) fn order<'a>(
        &self,
        call: Option<(usize, usize)>,
        keys: impl Iterator<Item = &'a str>,
    ) -> Option<Vec<String>> {
        let keys: BTreeSet<&str> = keys.collect();
        let same = |o: &Vec<String>| o.len() == keys.len() && o.iter().all(|k| keys.contains(k.as_str()));
        if let Some(o) = call.and_then(|c| self.at_call.get(&c)).filter(|o| same(o)) {
            return Some(o.clone());
        }
        let mut found = self.literals.iter().filter(|o| same(o));
        let first = found.next()?;
        found.all(|o| o == first).then(|| first.clone())
    }
}
