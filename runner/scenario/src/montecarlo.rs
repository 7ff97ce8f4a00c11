//! Monte Carlo in the language: the distributions a script draws settings from, and the
//! table of samples drawn reproducibly from the plan's seed (scenarios/README.md,
//! "Monte Carlo").

use model::noise::Rng;
use plan::{Plan, Sweep, SweepTable, TableKind, check_override, is_param_name, scaled};
use serde_json::Value;
use std::collections::BTreeMap;

/// How far a normal draw may stray, in standard deviations, before it is drawn again.
const NORMAL_TRUNCATION_SD: f64 = 3.0;

/// A distribution of one setting, as `monte_carlo` draws it (and `hssv regress` robust entries).
#[derive(Clone, Debug, PartialEq)]
pub enum Dist {
    /// Uniform on [lo, hi].
    Uniform { lo: f64, hi: f64 },
    /// Normal, truncated to mean ± 3 sd.
    Normal { mean: f64, sd: f64 },
    /// The nominal value times 1 + U(−r, r).
    UniformRel { r: f64 },
    /// The nominal value times 1 + N(0, sd), truncated to ± 3 sd.
    NormalRel { sd: f64 },
}

/// A distribution or a Monte Carlo draw refused: what is wrong with it, in a script's words.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct MonteCarloError(pub String);

impl From<String> for MonteCarloError {
    fn from(why: String) -> Self {
        Self(why)
    }
}

impl Dist {
    /// Reads a distribution map as the script's `uniform(…)`, `normal(…)`, … build it.
    pub(crate) fn from_map(m: &BTreeMap<String, f64>, kind: &str) -> Result<Self, String> {
        let get = |k: &str| m.get(k).copied().ok_or_else(|| format!("the {kind} distribution has no '{k}'"));
        let d = match kind {
            "uniform" => Dist::Uniform { lo: get("lo")?, hi: get("hi")? },
            "normal" => Dist::Normal { mean: get("mean")?, sd: get("sd")? },
            "uniform_rel" => Dist::UniformRel { r: get("r")? },
            "normal_rel" => Dist::NormalRel { sd: get("sd")? },
            other => {
                return Err(format!(
                    "unknown distribution '{other}' (known: uniform, normal, uniform_rel, normal_rel)"
                ));
            }
        };
        d.check().map(|()| d)
    }

    /// A distribution written as in a script: `uniform_rel(0.1)`, `normal(5.0, 0.2)`, ….
    pub fn parse(text: &str) -> Result<Self, MonteCarloError> {
        Ok(Self::parse_text(text)?)
    }

    fn parse_text(text: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "'{text}' is not a distribution: write uniform(lo, hi), normal(mean, sd), uniform_rel(r) or normal_rel(sd)"
            )
        };
        let (kind, rest) = text.trim().split_once('(').ok_or_else(bad)?;
        let args = rest.trim_end().strip_suffix(')').ok_or_else(bad)?;
        let nums: Vec<f64> =
            args.split(',').map(|a| a.trim().parse::<f64>().map_err(|_| bad())).collect::<Result<_, _>>()?;
        let keys: &[&str] = match kind.trim() {
            "uniform" => &["lo", "hi"],
            "normal" => &["mean", "sd"],
            "uniform_rel" => &["r"],
            "normal_rel" => &["sd"],
            _ => return Err(bad()),
        };
        if nums.len() != keys.len() {
            return Err(format!("{text}: {} takes {} number(s)", kind.trim(), keys.len()));
        }
        let m: BTreeMap<String, f64> = keys.iter().map(|k| k.to_string()).zip(nums).collect();
        Self::from_map(&m, kind.trim())
    }

    /// Refuses parameters that give no distribution or a non-positive relative factor.
    pub(crate) fn check(&self) -> Result<(), String> {
        match *self {
            Dist::Uniform { lo, hi } if !(lo.is_finite() && hi.is_finite() && lo < hi) => {
                Err(format!("uniform(lo, hi) needs finite lo < hi, got {lo}, {hi}"))
            }
            Dist::Normal { mean, sd } if !(mean.is_finite() && sd.is_finite() && sd > 0.0) => {
                Err(format!("normal(mean, sd) needs a finite mean and sd > 0, got {mean}, {sd}"))
            }
            Dist::UniformRel { r } if !(r > 0.0 && r < 1.0) => {
                Err(format!("uniform_rel(r) needs 0 < r < 1 (a fraction: 0.1 is ±10%), got {r}"))
            }
            Dist::NormalRel { sd } if !(sd > 0.0 && sd * NORMAL_TRUNCATION_SD < 1.0) => Err(format!(
                "normal_rel(sd) needs 0 < sd < {:.3} (a fraction: 0.05 is 5%; truncated at ±{NORMAL_TRUNCATION_SD} sd, \
                 the factor stays > 0), got {sd}",
                1.0 / NORMAL_TRUNCATION_SD
            )),
            _ => Ok(()),
        }
    }

    pub(crate) fn is_relative(&self) -> bool {
        matches!(self, Dist::UniformRel { .. } | Dist::NormalRel { .. })
    }

    /// The distribution as a script writes it.
    pub fn describe(&self) -> String {
        match self {
            Dist::Uniform { lo, hi } => format!("uniform({lo}, {hi})"),
            Dist::Normal { mean, sd } => format!("normal({mean}, {sd})"),
            Dist::UniformRel { r } => format!("uniform_rel({r})"),
            Dist::NormalRel { sd } => format!("normal_rel({sd})"),
        }
    }

    /// One draw: an absolute value, or the factor on the nominal value.
    fn draw(&self, rng: &mut Rng) -> f64 {
        match *self {
            Dist::Uniform { lo, hi } => lo + (hi - lo) * rng.uniform(),
            Dist::Normal { mean, sd } => mean + sd * truncated_normal(rng),
            Dist::UniformRel { r } => 1.0 + r * (2.0 * rng.uniform() - 1.0),
            Dist::NormalRel { sd } => 1.0 + sd * truncated_normal(rng),
        }
    }
}

/// Whether `name` may be drawn from `d` (what `monte_carlo` refuses otherwise).
pub(crate) fn check_draw(name: &str, d: &Dist) -> Result<(), String> {
    match name {
        "seed" => Err("monte_carlo draws a seed for every sample itself: do not draw 'seed'".into()),
        "tunnel_speed" if d.is_relative() => {
            Err("tunnel_speed: use an absolute distribution, like uniform(4.2, 4.6)".into())
        }
        "tunnel_speed" => Ok(()),
        n if is_param_name(n) => Ok(()),
        _ => check_override(name, &scaled(1.0)).map_err(String::from),
    }
}

/// The runs `monte_carlo(n, dists)` would make of the concrete plan `base`: `n` samples drawn
/// from its seed, each with a seed of its own, as points whose values are `base`'s own sweep
/// values (if any) and the draws. What the language and `hssv regress` robust entries share.
pub fn monte_carlo_points(
    base: &Plan,
    n: usize,
    dists: &[(String, Dist)],
) -> Result<Vec<Plan>, MonteCarloError> {
    Ok(points(base, n, dists)?)
}

fn points(base: &Plan, n: usize, dists: &[(String, Dist)]) -> Result<Vec<Plan>, String> {
    if n == 0 {
        return Err("monte_carlo needs at least one sample".into());
    }
    for (name, d) in dists {
        d.check()?;
        check_draw(name, d).map_err(|e| format!("{name}: {e}"))?;
    }
    let table = sample_table(n, dists, base.config.seed, &base.params)?;
    let sweep = Sweep::product(Vec::new(), vec![table], n).map_err(|e| e.to_string())?;
    let own = base.point.as_ref().map(|p| p.values.clone()).unwrap_or_default();
    let plan = Plan { sweep: Some(sweep), point: None, ..base.clone() };
    Ok(plan
        .points()
        .into_iter()
        .map(|mut p| {
            if let Some(pt) = &mut p.point {
                for (k, v) in &own {
                    pt.values.entry(k.clone()).or_insert_with(|| v.clone());
                }
            }
            p
        })
        .collect())
}

/// A standard normal draw within ± [`NORMAL_TRUNCATION_SD`] (drawn again outside; the
/// chance of even one redraw is 0.27%, and 64 in a row cannot happen in practice).
fn truncated_normal(rng: &mut Rng) -> f64 {
    for _ in 0..64 {
        let z = rng.normal();
        if z.abs() <= NORMAL_TRUNCATION_SD {
            return z;
        }
    }
    0.0
}

/// `n` samples of every named setting, and a seed per sample, from the plan's `seed`:
/// the same script and seed give the same samples. A relative draw on a dotted override
/// is stored as `{"scale": f}` (applied to the setting's own value when the run resolves
/// its configuration); on a parameter it is its default times the factor.
pub(crate) fn sample_table(
    n: usize,
    dists: &[(String, Dist)],
    seed: u64,
    param_defaults: &BTreeMap<String, Value>,
) -> Result<SweepTable, String> {
    let mut names: Vec<String> = vec!["seed".into()];
    names.extend(dists.iter().map(|(n, _)| n.clone()));
    let mut sources = vec!["one seed a sample, from the plan's seed".to_string()];
    sources.extend(dists.iter().map(|(_, d)| d.describe()));
    let mut rng = Rng::new(seed);
    let mut rows = Vec::with_capacity(n);
    for _ in 0..n {
        let mut row = Vec::with_capacity(names.len());
        row.push(Value::from(rng.next_u64() >> 1));
        for (name, d) in dists {
            let x = d.draw(&mut rng);
            let v = if !d.is_relative() {
                number(x)?
            } else if is_param_name(name) {
                let nominal = param_defaults.get(name).and_then(Value::as_f64).ok_or_else(|| {
                    format!("'{name}': a relative distribution needs a parameter whose default is a number")
                })?;
                number(nominal * x)?
            } else {
                scaled(x)
            };
            row.push(v);
        }
        rows.push(row);
    }
    Ok(SweepTable { kind: TableKind::MonteCarlo, names, rows, sources })
}

fn number(x: f64) -> Result<Value, String> {
    serde_json::Number::from_f64(x).map(Value::Number).ok_or_else(|| format!("a draw gave {x}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stats(n: usize, d: Dist) -> (f64, f64, f64, f64) {
        let t = sample_table(n, &[("vehicle.iyy".into(), d)], 7, &BTreeMap::new()).unwrap();
        let xs: Vec<f64> = t.rows.iter().map(|r| plan::scale_of(&r[1]).or(r[1].as_f64()).unwrap()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt();
        let min = xs.iter().cloned().fold(f64::INFINITY, f64::min);
        let max = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        (mean, sd, min, max)
    }

    #[test]
    fn draws_follow_their_distributions() {
        // Uniform on [−r, r] around 1: sd = r/√3.
        let (mean, sd, min, max) = stats(20_000, Dist::UniformRel { r: 0.1 });
        assert!((mean - 1.0).abs() < 0.002 && (sd - 0.1 / 3f64.sqrt()).abs() < 0.002, "{mean} {sd}");
        assert!(min >= 0.9 && max <= 1.1);
        // A normal truncated at 3 sd keeps 98.7% of its variance.
        let (mean, sd, min, max) = stats(20_000, Dist::Normal { mean: 5.0, sd: 0.5 });
        assert!((mean - 5.0).abs() < 0.02 && (sd - 0.5 * 0.9865f64.sqrt()).abs() < 0.01, "{mean} {sd}");
        assert!(min >= 3.5 && max <= 6.5);
    }

    #[test]
    fn the_same_seed_draws_the_same_samples_and_each_sample_has_its_own_seed() {
        let d = [("vehicle.iyy".to_string(), Dist::NormalRel { sd: 0.05 })];
        let a = sample_table(50, &d, 3, &BTreeMap::new()).unwrap();
        let b = sample_table(50, &d, 3, &BTreeMap::new()).unwrap();
        let c = sample_table(50, &d, 4, &BTreeMap::new()).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.rows, c.rows);
        let mut seeds: Vec<u64> = a.rows.iter().map(|r| r[0].as_u64().unwrap()).collect();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!(seeds.len(), 50);
    }

    #[test]
    fn a_relative_draw_on_a_parameter_scales_its_default() {
        let defaults = BTreeMap::from([("step_deg".to_string(), Value::from(5.0))]);
        let t = sample_table(10, &[("step_deg".into(), Dist::UniformRel { r: 0.2 })], 1, &defaults).unwrap();
        assert!(t.rows.iter().all(|r| (4.0..=6.0).contains(&r[1].as_f64().unwrap())));
        let none = sample_table(1, &[("p".into(), Dist::UniformRel { r: 0.2 })], 1, &BTreeMap::new());
        assert!(none.unwrap_err().contains("default is a number"));
    }

    #[test]
    fn distributions_read_as_scripts_write_them() {
        assert_eq!(Dist::parse("uniform_rel(0.1)"), Ok(Dist::UniformRel { r: 0.1 }));
        assert_eq!(Dist::parse(" normal(5, 0.5) "), Ok(Dist::Normal { mean: 5.0, sd: 0.5 }));
        assert!(Dist::parse("uniform_rel(1.5)").unwrap_err().0.contains("0 < r < 1"));
        assert!(Dist::parse("gauss(1)").unwrap_err().0.contains("is not a distribution"));
        assert!(Dist::parse("normal(1)").unwrap_err().0.contains("takes 2"));
    }

    #[test]
    fn monte_carlo_points_are_the_language_s_samples() {
        let base = crate::compile_str("settle(1.0); seed(9);", "mc", &Default::default()).unwrap().plan;
        let d = [("vehicle.iyy".to_string(), Dist::NormalRel { sd: 0.05 })];
        let pts = monte_carlo_points(&base, 5, &d).unwrap();
        let script = crate::compile_str(
            "settle(1.0); seed(9); monte_carlo(5, #{ \"vehicle.iyy\": normal_rel(0.05) });",
            "mc",
            &Default::default(),
        )
        .unwrap()
        .plan
        .points();
        let values = |p: &[Plan]| p.iter().map(|x| x.point.clone().unwrap().values).collect::<Vec<_>>();
        assert_eq!(values(&pts), values(&script), "the same draws and seeds as the script's");
        assert!(monte_carlo_points(&base, 2, &[("seed".into(), Dist::UniformRel { r: 0.1 })]).is_err());
    }

    #[test]
    fn nonsense_parameters_are_refused() {
        assert!(Dist::UniformRel { r: 1.5 }.check().is_err());
        assert!(Dist::NormalRel { sd: 0.5 }.check().is_err());
        assert!(Dist::Uniform { lo: 2.0, hi: 1.0 }.check().is_err());
        assert!(Dist::Normal { mean: 0.0, sd: 0.0 }.check().is_err());
    }
}
