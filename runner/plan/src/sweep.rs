//! Sweeps: named lists of values (axes) and tables of rows that set several names at
//! once (paired sweeps, Monte Carlo samples), expanded as a cartesian product into
//! numbered points; each point becomes one concrete plan carrying its swept values.
//! A point that sets script parameters carries its own timeline and checks (a
//! [`Variant`]): the script was evaluated once for each distinct set of parameters.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;

/// Names a sweep may vary besides the dotted overrides: run settings.
pub const SWEEP_CONFIG_KEYS: &[&str] = &["seed", "tunnel_speed"];

/// Whether a swept name is a script parameter (declared with `param`): a plain name,
/// neither a dotted override nor one of [`SWEEP_CONFIG_KEYS`].
pub fn is_param_name(name: &str) -> bool {
    !name.contains('.') && !SWEEP_CONFIG_KEYS.contains(&name)
}

/// A sweep: its axes, its tables, every point of their product in iteration order, and
/// the per-point timelines and checks where parameters shape them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sweep {
    pub axes: Vec<SweepAxis>,
    /// Rows that set several names together; they multiply with the axes like one axis.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tables: Vec<SweepTable>,
    pub points: Vec<SweepPoint>,
    /// What the script built for each distinct set of parameter values.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub variants: Vec<Variant>,
}

/// How a table's rows came to be.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TableKind {
    /// `sweep_zip`: the i-th values of every list together.
    Zip,
    /// `monte_carlo`: samples drawn from distributions, reproducibly from the plan's seed.
    MonteCarlo,
}

/// Names set together, one row a point.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepTable {
    pub kind: TableKind,
    pub names: Vec<String>,
    pub rows: Vec<Vec<Value>>,
    /// What each name was drawn from, as the script wrote it (Monte Carlo only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub sources: Vec<String>,
}

/// The parts of a plan a point's parameters changed.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    pub timeline: crate::Timeline,
    #[serde(default)]
    pub expectations: Vec<crate::Expectation>,
    #[serde(default)]
    pub assertions: Vec<crate::Assertion>,
    /// Overrides the script's `set(…)` gave differently with these parameters (a
    /// parameter-driven setting), applied over the plan's own.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub overrides: BTreeMap<String, Value>,
}

/// One swept name and its values in order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepAxis {
    pub name: String,
    pub values: Vec<Value>,
}

/// One point of a sweep: its 0-based iteration index, the value of each swept name, and
/// which [`Variant`] holds its timeline (none: the plan's own).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepPoint {
    pub index: usize,
    pub values: BTreeMap<String, Value>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<usize>,
}

impl SweepPoint {
    /// The point's script parameters (see [`is_param_name`]).
    pub fn params(&self) -> BTreeMap<String, Value> {
        self.values.iter().filter(|(k, _)| is_param_name(k)).map(|(k, v)| (k.clone(), v.clone())).collect()
    }

    /// The point's values in the order of `names` (a sweep's [`Sweep::names`]), then any it
    /// has besides them: the order the script wrote its sweeps in.
    pub fn in_order<'a>(&'a self, names: &'a [String]) -> impl Iterator<Item = (&'a String, &'a Value)> {
        in_order(&self.values, names)
    }
}

/// `values` in the order of `names`, then the rest in their own order.
pub fn in_order<'a>(
    values: &'a BTreeMap<String, Value>,
    names: &'a [String],
) -> impl Iterator<Item = (&'a String, &'a Value)> {
    let named = names.iter().filter_map(|n| values.get_key_value(n));
    named.chain(values.iter().filter(|(k, _)| !names.contains(k)))
}

impl Sweep {
    /// The cartesian product of the axes, the first axis varying slowest. Refuses an
    /// empty axis, a repeated name, or more than `max_points` points.
    pub fn grid(axes: Vec<SweepAxis>, max_points: usize) -> Result<Self, crate::PlanError> {
        Self::product(axes, Vec::new(), max_points)
    }

    /// The cartesian product of the axes and then the tables (each table one factor of
    /// its rows), the first factor varying slowest. Refuses an empty axis or table, rows
    /// of the wrong width, a name given twice, or more than `max_points` points.
    pub fn product(
        axes: Vec<SweepAxis>,
        tables: Vec<SweepTable>,
        max_points: usize,
    ) -> Result<Self, crate::PlanError> {
        let mut names: Vec<&str> = Vec::new();
        let mut sizes: Vec<usize> = Vec::new();
        for a in &axes {
            if a.values.is_empty() {
                return Err(crate::PlanError::EmptySweep(a.name.clone()));
            }
            names.push(&a.name);
            sizes.push(a.values.len());
        }
        for t in &tables {
            let first = t.names.first().map_or("?", String::as_str);
            if t.rows.is_empty() || t.names.is_empty() {
                return Err(crate::PlanError::EmptyTable(first.to_string()));
            }
            if let Some(r) = t.rows.iter().position(|r| r.len() != t.names.len()) {
                return Err(crate::PlanError::RaggedRow { row: r, name: first.to_string() });
            }
            names.extend(t.names.iter().map(String::as_str));
            sizes.push(t.rows.len());
        }
        for (i, n) in names.iter().enumerate() {
            if names[..i].contains(n) {
                return Err(crate::PlanError::SweptTwice(n.to_string()));
            }
        }
        let count = sizes.iter().fold(1usize, |n, s| n.saturating_mul(*s));
        if count > max_points {
            return Err(crate::PlanError::TooManyPoints { count, max: max_points });
        }
        let points = (0..count)
            .map(|index| {
                let mut rest = index;
                let mut values = BTreeMap::new();
                for t in tables.iter().rev() {
                    let row = &t.rows[rest % t.rows.len()];
                    rest /= t.rows.len();
                    for (n, v) in t.names.iter().zip(row) {
                        values.insert(n.clone(), v.clone());
                    }
                }
                for a in axes.iter().rev() {
                    values.insert(a.name.clone(), a.values[rest % a.values.len()].clone());
                    rest /= a.values.len();
                }
                SweepPoint { index, values, variant: None }
            })
            .collect();
        Ok(Self { axes, tables, points, variants: Vec::new() })
    }

    /// Every swept name in the order the script wrote them: the axes (the first varies
    /// slowest), then each table's names.
    pub fn names(&self) -> Vec<String> {
        self.axes
            .iter()
            .map(|a| a.name.clone())
            .chain(self.tables.iter().flat_map(|t| t.names.clone()))
            .collect()
    }

    /// Whether any swept name is a script parameter.
    pub fn has_params(&self) -> bool {
        self.axes
            .iter()
            .map(|a| &a.name)
            .chain(self.tables.iter().flat_map(|t| &t.names))
            .any(|n| is_param_name(n))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn axis(name: &str, values: Vec<Value>) -> SweepAxis {
        SweepAxis { name: name.into(), values }
    }

    #[test]
    fn the_product_counts_and_orders_its_points() {
        let s = Sweep::grid(
            vec![axis("a", vec![json!(1), json!(2)]), axis("b", vec![json!(10), json!(20), json!(30)])],
            100,
        )
        .unwrap();
        assert_eq!(s.points.len(), 6);
        assert!(s.points.iter().enumerate().all(|(i, p)| p.index == i));
        let p4 = &s.points[4];
        assert_eq!((&p4.values["a"], &p4.values["b"]), (&json!(2), &json!(20)));
    }

    #[test]
    fn a_point_lists_its_values_in_the_order_the_sweeps_were_written() {
        let s = Sweep::grid(
            vec![axis("tunnel_speed", vec![json!(4.0)]), axis("gain_scale", vec![json!(0.8), json!(1.2)])],
            100,
        )
        .unwrap();
        assert_eq!(s.names(), ["tunnel_speed", "gain_scale"]);
        let names = s.names();
        let keys: Vec<&String> = s.points[1].in_order(&names).map(|(k, _)| k).collect();
        assert_eq!(keys, ["tunnel_speed", "gain_scale"]);
        assert_eq!(
            s.points[1].in_order(&[]).map(|(k, _)| k.as_str()).collect::<Vec<_>>(),
            ["gain_scale", "tunnel_speed"]
        );
    }

    #[test]
    fn empty_repeated_or_too_large_sweeps_are_refused() {
        assert!(Sweep::grid(vec![axis("a", vec![])], 10).unwrap_err().to_string().contains("no values"));
        let twice = vec![axis("a", vec![json!(1)]), axis("a", vec![json!(2)])];
        assert!(Sweep::grid(twice, 10).unwrap_err().to_string().contains("swept twice"));
        let big = vec![axis("a", vec![json!(1); 100]), axis("b", vec![json!(1); 100])];
        assert!(Sweep::grid(big, 1000).unwrap_err().to_string().contains("10000 points"));
    }

    #[test]
    fn a_table_sets_its_names_together_and_multiplies_with_the_axes() {
        let zip = SweepTable {
            kind: TableKind::Zip,
            names: vec!["f".into(), "bound".into()],
            rows: vec![vec![json!(0.5), json!(1.0)], vec![json!(2.0), json!(3.0)]],
            sources: vec![],
        };
        let s =
            Sweep::product(vec![axis("seed", vec![json!(1), json!(2), json!(3)])], vec![zip], 100).unwrap();
        assert_eq!(s.points.len(), 6);
        let p = &s.points[3];
        assert_eq!(
            (&p.values["seed"], &p.values["f"], &p.values["bound"]),
            (&json!(2), &json!(2.0), &json!(3.0))
        );
        assert_eq!(p.params().keys().collect::<Vec<_>>(), ["bound", "f"]);
        assert!(s.has_params());
        let ragged =
            SweepTable { kind: TableKind::Zip, names: vec!["a".into()], rows: vec![vec![]], sources: vec![] };
        assert!(Sweep::product(vec![], vec![ragged], 10).unwrap_err().to_string().contains("wrong number"));
    }
}
