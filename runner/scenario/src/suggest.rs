//! "Did you mean" for unknown names: the closest known name by edit distance, when it
//! is close enough to be a likely typo.

/// The known name closest to `name`, if at most a third of its letters differ; else the
/// one name that starts with it (`overshoot` for `overshoot_pct_max`: the unit left out).
pub(crate) fn did_you_mean<'a>(name: &str, known: &[&'a str]) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).max(1);
    let close = known
        .iter()
        .map(|k| (distance(name, k), *k))
        .filter(|(d, _)| *d <= limit)
        .min_by_key(|(d, _)| *d)
        .map(|(_, k)| k);
    let mut prefixed = known.iter().filter(|k| name.len() >= 3 && k.starts_with(&format!("{name}_")));
    close.or_else(|| match (prefixed.next(), prefixed.next()) {
        (Some(k), None) => Some(*k),
        _ => None,
    })
}

/// Levenshtein distance (insertions, deletions, substitutions), by characters.
fn distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diag = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let next = (diag + usize::from(ca != *cb)).min(row[j] + 1).min(row[j + 1] + 1);
            diag = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_typo_finds_its_name_and_a_stranger_finds_none() {
        let known = ["gust_hz", "step_deg", "overshoot_pct_max"];
        assert_eq!(did_you_mean("gust_hx", &known), Some("gust_hz"));
        assert_eq!(did_you_mean("overshot_pct_max", &known), Some("overshoot_pct_max"));
        assert_eq!(did_you_mean("tunnel", &known), None);
        assert_eq!(did_you_mean("overshoot", &known), Some("overshoot_pct_max"));
        assert_eq!(did_you_mean("loop", &["loop_a", "loop_b"]), None, "two names start with it");
        assert_eq!(distance("kitten", "sitting"), 3);
    }
}
