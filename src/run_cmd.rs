//! `hssv run`: compile a scenario, execute every run of its plan on this machine and
//! print the metrics, checks and verdict; for a sweep, a table of the points against the
//! checks and the campaign statistics. Exit 0 pass, 1 fail, 2 error.

use campaign::{PlanResult, RunOptions, RunResult, Shared, apply_settings, run_plan, stats};
use model::hash::source_hash;
use plan::{PlanLimits, RecordPolicy, metric_info};
use scenario::{ScenarioOptions, compile_file};
use serde::Serialize;
use sim::verdict::{Check, Verdict};
use std::fmt::Write;
use std::io::IsTerminal;
use std::path::PathBuf;

use crate::problem::Failure;

/// The arguments of `hssv run`.
#[derive(clap::Args, Debug)]
pub struct RunArgs {
    /// The scenario (.rhai) file.
    pub file: PathBuf,
    /// Where the forces come from instead of the script's backend(...): the simulated
    /// transducer, the nonlinear model alone (the prediction), or the rig.
    #[arg(long, value_enum)]
    pub backend: Option<api::enums::Backend>,
    /// Seed of the run's random generators.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Override a parameter, e.g. --set vehicle.fin_cl_alpha=3.6 (repeatable).
    #[arg(long = "set", value_name = "NAME=VALUE")]
    pub sets: Vec<String>,
    /// Folder for one MCAP recording per run.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder for one CSV per run: the samples and the nonlinear prediction beside them.
    #[arg(long, value_name = "DIR")]
    pub csv: Option<PathBuf>,
    /// Which runs keep their recording in --out (default: the script's record(...); all, or
    /// for a sweep of more than 100 points its failures and first point).
    #[arg(long, value_enum, value_name = "POLICY")]
    pub record: Option<RecordPolicy>,
    /// Print one JSON object with the verdict and every run; errors too, as a JSON problem on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `run --json`: notes about the command's settings, then the plan's result.
#[derive(Serialize)]
struct Report<'a> {
    #[serde(skip_serializing_if = "Vec::is_empty")]
    notes: Vec<String>,
    #[serde(flatten)]
    result: &'a PlanResult,
}

/// What the command's own settings did: they apply to every run and win over the script's.
fn notes(args: &RunArgs) -> Vec<String> {
    let mut given: Vec<String> = args.sets.iter().map(|s| format!("--set {s}")).collect();
    if let Some(s) = args.seed {
        given.push(format!("--seed {s}"));
    }
    if let Some(b) = &args.backend {
        given.push(format!("--backend {b}"));
    }
    if given.is_empty() {
        return Vec::new();
    }
    vec![format!(
        "{} appl{} to every run: settings given to the command win over the script's set(), seed() and backend()",
        given.join(", "),
        if given.len() == 1 { "ies" } else { "y" }
    )]
}

/// Runs the scenario; returns what to print and the exit code.
pub fn run(args: &RunArgs) -> Result<(String, u8), Failure> {
    let source = std::fs::read_to_string(&args.file)
        .map_err(|source| model::Error::Io { path: args.file.display().to_string(), source })?;
    let mut plan = compile_file(&args.file, &ScenarioOptions::default())
        .map_err(|e| Failure::in_file(&args.file, e))?
        .plan;
    apply_settings(&mut plan, args.backend.map(api::enums::Backend::as_str), args.seed, &args.sets)?;
    if let Some(policy) = args.record {
        plan.config.record = Some(policy);
    }
    let limits = PlanLimits::default();
    plan.validate(&limits).map_err(|e| Failure::limits(&args.file, &plan, &limits, e))?;
    for w in &plan.warnings {
        eprintln!("{}: warning: {w}", args.file.display());
    }
    // Every point is resolved and preflighted before anything runs, so a bad override fails
    // fast and writes nothing.
    campaign::preflight(&plan).map_err(|e| Failure::unplaced(&args.file, e))?;
    let shared = std::sync::Arc::new(Shared::default());
    for point in plan.points() {
        shared.resolve(&point).map_err(|e| Failure::in_file(&args.file, e))?;
    }
    for dir in [&args.out, &args.csv].into_iter().flatten() {
        std::fs::create_dir_all(dir)
            .map_err(|source| model::Error::Io { path: dir.display().to_string(), source })?;
    }
    let opts = RunOptions {
        out_dir: args.out.clone(),
        csv_dir: args.csv.clone(),
        scenario: args.file.display().to_string(),
        scenario_hash: source_hash(&source),
        threads: 0,
        stop: None,
        realtime: false,
        rig: None,
        shared: Some(shared),
        preconditions: None,
        notes: None,
        evidence: false,
    };
    let total = plan.run_count();
    let bar = (std::io::stderr().is_terminal() && !args.json).then(|| {
        let bar = indicatif::ProgressBar::new(total as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{bar:40}] {pos}/{len} runs {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let result = run_plan(&plan, &opts, &|done, _| {
        if let Some(b) = &bar {
            b.set_position(done as u64);
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let environment =
        result.runs.iter().any(|r| r.error_class == Some(model::error::ErrorClass::Environment));
    let code = match result.verdict {
        Verdict::Pass | Verdict::NotSet => crate::exit::PASS,
        Verdict::Fail | Verdict::Inconclusive => crate::exit::FAIL,
        Verdict::Error if environment => crate::exit::ENVIRONMENT,
        Verdict::Aborted | Verdict::Error => crate::exit::BAD_INPUT,
    };
    let notes = notes(args);
    let out = if args.json {
        serde_json::to_string_pretty(&Report { notes, result: &result })
            .unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
    } else {
        to_text(&result, &notes)
    };
    Ok((out, code))
}

/// A swept value as the text shows it (a relative draw as `×f`).
fn value_text(v: &serde_json::Value) -> String {
    match plan::scale_of(v) {
        Some(f) => format!("×{f:.4}"),
        None => v.to_string(),
    }
}

/// `  (line 5, column 1)`, naming the module when the check came from one.
fn at_text(c: &Check) -> String {
    c.at.as_ref().map(|a| format!(" ({a})")).unwrap_or_default()
}

fn to_text(r: &PlanResult, notes: &[String]) -> String {
    let mut s = String::new();
    for n in notes {
        let _ = writeln!(s, "note: {n}");
    }
    for run in &r.runs {
        let params: Vec<String> = plan::in_order(&run.params, &r.swept)
            .filter(|(k, _)| k.as_str() != "seed")
            .map(|(k, v)| format!("{k}={}", value_text(v)))
            .collect();
        let _ = writeln!(
            s,
            "run {} {} [{} seed {}]{}",
            run.index,
            run.verdict.name().to_uppercase(),
            run.backend,
            run.seed,
            if params.is_empty() { String::new() } else { format!("  {}", params.join(" ")) }
        );
        if let Some(e) = &run.error {
            let _ = writeln!(s, "  error: {e}");
        }
        for (k, v) in &run.metrics {
            let unit = metric_info(k).map_or("", |m| m.unit);
            let _ = writeln!(s, "  {k:<28} {v:>12.4} {unit}");
        }
        let unsettled: Vec<String> = run
            .steps
            .iter()
            .filter(|st| !st.settled)
            .map(|st| format!("#{} at {:.3} s", st.index, st.t0))
            .collect();
        if !unsettled.is_empty() {
            let _ = writeln!(
                s,
                "  {:<28} {:>12} (step {})",
                "settling_time_s_max",
                "not settled",
                unsettled.join(", ")
            );
        }
        for c in &run.checks {
            let label = if c.kind == "report" { "report" } else { c.verdict.name() };
            let _ = writeln!(s, "  [{label:<12}] {}{}: {}", c.name, at_text(c), c.message);
        }
        if let Some(a) = &run.artifact {
            let _ = writeln!(s, "  recording: {}", a.display());
        }
        if let Some(a) = &run.csv {
            let _ = writeln!(s, "  csv: {}", a.display());
        }
    }
    if r.runs.len() > 1 {
        s.push_str(&points_table(&r.runs, &r.swept));
    }
    if let Some(st) = &r.stats {
        s.push_str(&stats::to_text(st));
    }
    let _ = write!(s, "verdict: {}", r.verdict.name().to_uppercase());
    s
}

/// Which column a check belongs to: the script line that wrote it (a bound that depends on a
/// parameter still has one column), else its name.
fn column_key(c: &Check) -> String {
    match &c.at {
        Some(a) => format!("{}@{}", c.kind, a.short()),
        None => format!("{}#{}", c.kind, c.name),
    }
}

/// One cell: measured value, bound and margin; `✗` marks a failing one.
fn cell(c: &Check) -> String {
    let num = |v: f64| plan::bound_text((v * 1e4).round() / 1e4);
    let value = match c.measured {
        Some(v) => num(v),
        None if c.message.starts_with("not settled") => "not settled".into(),
        None => "—".into(),
    };
    let bound = c.limit.as_ref().map(|l| format!(" {l}")).unwrap_or_default();
    let margin = c
        .margin
        .map(|m| match num(m) {
            z if z == "0" => " (at the bound)".to_string(),
            m if m.starts_with('-') => format!(" ({m})"),
            m => format!(" (+{m})"),
        })
        .unwrap_or_default();
    let mark = match c.verdict {
        Verdict::Pass | Verdict::NotSet => "",
        Verdict::Inconclusive => "? ",
        _ => "✗ ",
    };
    format!("{mark}{value}{bound}{margin}")
}

/// The points of a sweep (their parameters, in the order the script swept them) against
/// the checks, one row a point.
fn points_table(runs: &[RunResult], swept: &[String]) -> String {
    let mut keys: Vec<(String, String)> = Vec::new();
    for run in runs {
        for c in &run.checks {
            let k = column_key(c);
            match keys.iter_mut().find(|(have, _)| *have == k) {
                None => keys.push((k, format!("{}{}", c.name, at_text(c)))),
                // A bound that differs per point: the legend names no point's bound.
                Some((_, legend)) if !legend.starts_with(&c.name) && !c.bound.is_empty() => {
                    let unit = c.limit.as_ref().map_or(String::new(), |l| format!(" {}", l.unit));
                    let with_unit = format!("{}{unit}", c.bound);
                    let bound = if c.name.contains(&with_unit) { with_unit } else { c.bound.clone() };
                    let per_point = format!("{}{}", c.name.replace(&bound, "(bound per point)"), at_text(c));
                    if !per_point.contains("(bound per point)") {
                        *legend = format!("{}{} (bound per point)", c.name, at_text(c));
                    } else {
                        *legend = per_point;
                    }
                }
                Some(_) => {}
            }
        }
    }
    let mut params: Vec<&String> = Vec::new();
    for run in runs {
        for (k, _) in plan::in_order(&run.params, swept) {
            if !params.contains(&k) {
                params.push(k);
            }
        }
    }
    let mut header: Vec<String> = vec!["point".into()];
    header.extend(params.iter().map(|p| p.rsplit('.').next().unwrap_or(p).to_string()));
    header.push("verdict".into());
    header.extend((1..=keys.len()).map(|i| format!("C{i}")));
    let rows: Vec<Vec<String>> = runs
        .iter()
        .map(|run| {
            let mut row = vec![format!("#{}", run.index)];
            row.extend(params.iter().map(|p| run.params.get(*p).map_or("—".into(), value_text)));
            row.push(run.verdict.name().into());
            for (k, _) in &keys {
                row.push(run.checks.iter().find(|c| column_key(c) == *k).map_or("—".into(), cell));
            }
            row
        })
        .collect();
    let widths: Vec<usize> = (0..header.len())
        .map(|i| {
            rows.iter().map(|r| r[i].chars().count()).chain([header[i].chars().count()]).max().unwrap_or(0)
        })
        .collect();
    let line = |cells: &[String]| {
        let padded: Vec<String> = cells
            .iter()
            .zip(&widths)
            .map(|(c, w)| format!("{c}{}", " ".repeat(w - c.chars().count())))
            .collect();
        format!("  {}", padded.join("  ").trim_end())
    };
    let mut s = format!(
        "points against checks ({} points; each cell: measured bound (margin), ✗ fails):\n",
        runs.len()
    );
    for (i, (_, name)) in keys.iter().enumerate() {
        let _ = writeln!(s, "  C{}  {name}", i + 1);
    }
    let _ = writeln!(s, "{}", line(&header));
    for r in &rows {
        let _ = writeln!(s, "{}", line(r));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(measured: f64, bound: f64, verdict: Verdict) -> Check {
        let comparison = plan::Comparison::Lt { bound };
        Check {
            name: format!("overshoot_pct_max < {bound} %"),
            kind: "metric".into(),
            verdict,
            measured: Some(measured),
            bound: format!("< {bound} %"),
            limit: comparison.limit("%"),
            margin: comparison.margin(measured),
            ..Check::default()
        }
    }

    #[test]
    fn a_cell_shows_the_bound_with_its_unit_and_a_zero_margin_as_at_the_bound() {
        assert_eq!(cell(&check(10.0, 10.0, Verdict::Fail)), "✗ 10 < 10 % (at the bound)");
        assert_eq!(cell(&check(8.0, 10.0, Verdict::Pass)), "8 < 10 % (+2)");
        assert_eq!(cell(&check(12.5, 10.0, Verdict::Fail)), "✗ 12.5 < 10 % (-2.5)");
    }
}
