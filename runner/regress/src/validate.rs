//! Validation of a baseline file: every number, name and range, with messages that
//! name the field (`scenarios.steps.robust.seeds must be 1 to 1000, got 0`).

use super::baseline::{
    Baseline, FORMAT, MAX_ROBUST_SEEDS, RobustSpec, ScenarioBaseline, Tolerance, TraceSettings, VERSION,
};
use model::error::{Result, config_err};

impl Baseline {
    /// Checks the format, the version and every number.
    pub fn validate(&self) -> Result<()> {
        if self.format != FORMAT {
            return Err(config_err(format!("format must be \"{FORMAT}\", got \"{}\"", self.format)));
        }
        if self.version != VERSION {
            return Err(config_err(format!(
                "version {} is not supported (this hssv reads {VERSION})",
                self.version
            )));
        }
        for (k, t) in &self.defaults.tolerances {
            t.check(&format!("defaults.tolerances.{k}"))?;
        }
        self.defaults.trace.check("defaults.trace")?;
        for (k, f) in &self.defaults.agreement {
            check_floor(k, *f, "defaults.agreement")?;
        }
        for (name, s) in &self.scenarios {
            validate_scenario(name, s)?;
        }
        Ok(())
    }
}

fn check_floor(name: &str, floor: f64, at: &str) -> Result<()> {
    if !super::AGREEMENT_METRICS.contains(&name) {
        return Err(config_err(format!(
            "{at}: unknown agreement metric '{name}' (known: {})",
            super::AGREEMENT_METRICS.join(", ")
        )));
    }
    if !floor.is_finite() || floor > 100.0 {
        return Err(config_err(format!("{at}.{name} must be a fit % of at most 100, got {floor}")));
    }
    Ok(())
}

fn validate_scenario(name: &str, s: &ScenarioBaseline) -> Result<()> {
    let at = format!("scenarios.{name}");
    if let Some(t) = &s.trace {
        TraceSettings::default().with(Some(t)).check(&format!("{at}.trace"))?;
    }
    for (k, f) in &s.agreement {
        if let Some(f) = f {
            check_floor(k, *f, &format!("{at}.agreement"))?;
        } else if !super::AGREEMENT_METRICS.contains(&k.as_str()) {
            check_floor(k, 0.0, &format!("{at}.agreement"))?;
        }
    }
    if let Some(r) = &s.robust {
        validate_robust(r, &format!("{at}.robust"))?;
    }
    for (i, p) in &s.points {
        let at = format!("{at}.points.{i}");
        for (m, b) in &p.metrics {
            if !b.value.is_finite() {
                return Err(config_err(format!("{at}.metrics.{m}.value must be a finite number")));
            }
            b.tolerance().check(&format!("{at}.metrics.{m}"))?;
        }
        for (m, b) in &p.robust {
            let ok = [b.worst, b.p50, b.p95].iter().all(|v| v.is_finite());
            if !ok {
                return Err(config_err(format!(
                    "{at}.robust.{m}: worst, p50 and p95 must be finite numbers"
                )));
            }
            Tolerance { abs: b.abs, rel: b.rel, worse: None }.check(&format!("{at}.robust.{m}"))?;
        }
        if let Some(t) = &p.theta {
            if !(t.rate_hz > 0.0 && t.rate_hz <= 1000.0) {
                return Err(config_err(format!(
                    "{at}.theta.rate_hz must be in (0, 1000] Hz, got {}",
                    t.rate_hz
                )));
            }
            if let Some(k) = t.theta_deg.iter().position(|v| !v.is_finite()) {
                return Err(config_err(format!("{at}.theta.theta_deg[{k}] is not a finite number")));
            }
        }
    }
    Ok(())
}

fn validate_robust(r: &RobustSpec, at: &str) -> Result<()> {
    if r.seeds == 0 || r.seeds > MAX_ROBUST_SEEDS {
        return Err(config_err(format!("{at}.seeds must be 1 to {MAX_ROBUST_SEEDS}, got {}", r.seeds)));
    }
    for (name, p) in &r.perturb {
        super::robust::check_perturb_name(name).map_err(|e| config_err(format!("{at}.perturb: {e}")))?;
        p.dist().map_err(|e| config_err(format!("{at}.perturb.{name}: {e}")))?;
    }
    Ok(())
}
