//! Property: random finite vehicle overrides within the validated ranges (`model::vehicle::RANGES`)
//! never hang a run and never end in a non-error run with non-finite data. Seeded, so a
//! failure names its draw and reproduces.

use campaign::run::RunSpec;
use model::vehicle::RANGES;
use std::time::Duration;

/// Draws per test run; each flies 1.5 s of simulated time on both the prediction and the backend.
const DRAWS: usize = 40;
/// Longest a single draw may take (a debug build on a loaded machine takes well under a second).
const LIMIT: Duration = Duration::from_secs(60);

struct Rng(u64);

impl Rng {
    fn unit(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Log-uniform over a positive range, else uniform.
    fn within(&mut self, lo: f64, hi: f64) -> f64 {
        let u = self.unit();
        if lo > 0.0 { (lo.ln() + u * (hi.ln() - lo.ln())).exp() } else { lo + u * (hi - lo) }
    }
}

fn plan_with(overrides: &[(String, f64)], backend: &str) -> plan::Plan {
    let src = "settle(0.5); pitch_to(deg(2.0)); hold(1.0); expect(\"overshoot_pct_max\", \"<\", 50.0);";
    let mut plan = scenario::compile_str(src, "prop", &scenario::ScenarioOptions::default()).unwrap().plan;
    plan.config.backend = plan::Backend::parse(backend).unwrap();
    for (k, v) in overrides {
        plan.config.overrides.insert(format!("vehicle.{k}"), serde_json::json!(v));
    }
    plan
}

#[test]
fn finite_overrides_within_the_ranges_never_hang_nor_pass_on_non_finite_data() {
    let mut rng = Rng(0x5DEE_CE66_D1CE_4E5B);
    let (mut ran, mut refused, mut errored) = (0, 0, 0);
    for draw in 0..DRAWS {
        // A few fields at a time, so some draws stay flyable and reach the loop.
        let mut overrides = Vec::new();
        for &(name, lo, hi, _) in RANGES {
            if rng.unit() < 0.25 {
                overrides.push((name.to_string(), rng.within(lo, hi)));
            }
        }
        let backend = if draw % 2 == 0 { "sim" } else { "nonlinear" };
        let plan = plan_with(&overrides, backend);
        let what = format!("draw {draw} ({backend}): {overrides:?}");
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let out = RunSpec::from_plan(&plan).and_then(|s| {
                s.preflight()?;
                let o = s.run()?;
                Ok((o, s.timeline.steps.len()))
            });
            let _ = tx.send(out.map_err(|e| e.to_string()));
        });
        match rx.recv_timeout(LIMIT).unwrap_or_else(|_| panic!("{what} did not end within {LIMIT:?}")) {
            Err(e) if e.contains("not finite") || e.contains("numerical") => errored += 1,
            Err(_) => refused += 1,
            Ok((o, _)) => {
                ran += 1;
                for s in o.trace.iter().chain(o.prediction.iter()) {
                    let st = &s.obs.state;
                    let all =
                        [s.t, st.u, st.w, st.q, st.theta, s.obs.surfaces.cav, s.obs.surfaces.fin, s.cmd.cav];
                    assert!(
                        all.iter().all(|v| v.is_finite()),
                        "{what}: non-finite data in a finished run: {s:?}"
                    );
                }
            }
        }
    }
    // The property is about the ones that fly: make sure some did.
    assert!(ran > 0, "no draw flew (refused {refused}, errored {errored})");
}
