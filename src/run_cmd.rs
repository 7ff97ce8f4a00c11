//! `hssv run`: compile a scenario, execute every run of its plan on this machine and
//! print the metrics, checks and verdict. Exit 0 pass, 1 fail, 2 error.

use campaign::{PlanResult, RunOptions, Shared, apply_settings, run_plan, stats};
use model::hash::source_hash;
use plan::{PlanLimits, RecordPolicy, metric_info};
use scenario::{ScenarioOptions, compile_file};
use sim::verdict::Verdict;
use std::fmt::Write;
use std::io::IsTerminal;
use std::path::PathBuf;

/// The arguments of `hssv run`.
pub struct RunArgs {
    pub file: PathBuf,
    pub backend: Option<String>,
    pub seed: Option<u64>,
    pub sets: Vec<String>,
    pub out: Option<PathBuf>,
    /// Which runs keep their recording (`all`, `failures`, `none`) instead of the script's.
    pub record: Option<String>,
    pub json: bool,
}

/// Runs the scenario; returns what to print and the exit code.
pub fn run(args: &RunArgs) -> model::Result<(String, u8)> {
    let in_file = |e: model::Error| model::Error::Config(format!("{}: {e}", args.file.display()));
    let source = std::fs::read_to_string(&args.file)
        .map_err(|source| model::Error::Io { path: args.file.display().to_string(), source })?;
    let mut plan = compile_file(&args.file, &ScenarioOptions::default()).map_err(in_file)?.plan;
    apply_settings(&mut plan, args.backend.as_deref(), args.seed, &args.sets)?;
    if let Some(r) = &args.record {
        let policy = RecordPolicy::parse(r).map_err(|e| model::Error::Config(format!("--record: {e}")))?;
        plan.config.record = Some(policy);
    }
    plan.validate(&PlanLimits::default()).map_err(in_file)?;
    for w in &plan.warnings {
        eprintln!("{}: warning: {w}", args.file.display());
    }
    // Every point is resolved and preflighted before anything runs, so a bad override fails
    // fast and writes nothing.
    campaign::preflight(&plan).map_err(in_file)?;
    let shared = std::sync::Arc::new(Shared::default());
    for point in plan.points() {
        shared.resolve(&point).map_err(in_file)?;
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir)
            .map_err(|source| model::Error::Io { path: dir.display().to_string(), source })?;
    }
    let opts = RunOptions {
        out_dir: args.out.clone(),
        scenario: args.file.display().to_string(),
        scenario_hash: source_hash(&source),
        threads: 0,
        stop: None,
        realtime: false,
        rig: None,
        shared: Some(shared),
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
    let code = match result.verdict {
        Verdict::Pass | Verdict::NotSet => 0,
        Verdict::Fail | Verdict::Inconclusive => 1,
        Verdict::Aborted | Verdict::Error => 2,
    };
    let out = if args.json { to_json(&result) } else { to_text(&result) };
    Ok((out, code))
}

fn to_json(r: &PlanResult) -> String {
    serde_json::to_string_pretty(r).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}

fn to_text(r: &PlanResult) -> String {
    let mut s = String::new();
    for run in &r.runs {
        let params: Vec<String> = run
            .params
            .iter()
            .filter(|(k, _)| k.as_str() != "seed")
            .map(|(k, v)| match plan::scale_of(v) {
                Some(f) => format!("{k}=×{f:.4}"),
                None => format!("{k}={v}"),
            })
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
        for c in &run.checks {
            let at = c.at.as_deref().map(|a| match a.split_once(':') {
                Some((module, rest)) if rest.contains(':') => format!(" ({module}, line {rest})"),
                _ => format!(" (line {a})"),
            });
            let at = at.unwrap_or_default();
            let _ = writeln!(s, "  [{:<12}] {}{at}: {}", c.verdict.name(), c.name, c.message);
        }
        if let Some(a) = &run.artifact {
            let _ = writeln!(s, "  recording: {}", a.display());
        }
    }
    if let Some(st) = &r.stats {
        s.push_str(&stats::to_text(st));
    }
    let _ = write!(s, "verdict: {}", r.verdict.name().to_uppercase());
    s
}
