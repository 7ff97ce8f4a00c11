//! `hssv regress`: the nightly regression suite — every scenario of a folder (and every
//! sweep point and robust run) in parallel, here or (`--server URL`) as runs on a server,
//! judged by its own checks and against the baseline; JUnit XML and an HTML report on
//! request. Exit 0 all pass, 1 any fails, 2 error.

use crate::exit::CommandError;
use plan::RecordPolicy;
use regress::{Baseline, Suite, execute_into, html, jobs, judge, junit};
use server::suite::remote::Remote;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `hssv regress`.
#[derive(clap::Args, Debug)]
pub struct RegressArgs {
    /// The folder of scenarios (its `*.rhai` files).
    #[arg(default_value = "scenarios/regression")]
    pub dir: PathBuf,
    /// The baseline file (default DIR/baseline.json).
    #[arg(long)]
    pub baseline: Option<PathBuf>,
    /// Write the measured values as the new baseline (tolerances, floors and robustness entries are kept).
    #[arg(long)]
    pub update_baseline: bool,
    /// Write a JUnit XML file.
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
    /// Write a self-contained HTML report.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// Run each case on this server (`http://HOST:PORT`, token from HSSV_TOKEN) instead of
    /// here; the judged suite is stored there too.
    #[arg(long, value_name = "URL")]
    pub server: Option<String>,
    /// With --server: every case flies this stored controller version (NAME@VERSION, a
    /// preset or a hash), and the suite run verifies it (a failure revokes its approval).
    #[arg(long, value_name = "NAME@VERSION", requires = "server")]
    pub controller: Option<String>,
    /// Every case flies this vehicle instead of its scenario's own: a preset, a vehicle file,
    /// or with --server a stored NAME@VERSION. Its baseline is DIR/baselines/VEHICLE.json
    /// (a baseline recorded on one vehicle never judges another).
    #[arg(long, value_name = "NAME@VERSION")]
    pub vehicle: Option<String>,
    /// Folder for the cases' MCAP recordings (one subfolder per case; without it nothing is
    /// recorded here).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Which cases keep their recording (default: each script's record(...), else all). With
    /// --server only all: the suite reads every case's recording back.
    #[arg(long, value_enum, value_name = "POLICY")]
    pub record: Option<RecordPolicy>,
    /// Worker threads (default: one per core; ignored with --server).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Print the suite's content hash (its scenarios and baseline) and run nothing: the value a
    /// server's `[promotion] suites` entry pins.
    #[arg(long, conflicts_with_all = ["update_baseline", "server", "junit", "report", "out"])]
    pub content_hash: bool,
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("{}: {e}", path.display()))
}

/// What a suite run gave: its summary, its exit code, and, with --server, what the server
/// stored (whether it moved a controller's state).
pub struct Outcome {
    pub text: String,
    pub code: u8,
    pub stored: Option<api::SuiteStored>,
}

fn regress(args: &RegressArgs) -> Result<Outcome, CommandError> {
    let started = Instant::now();
    let mut remote = args.server.as_deref().map(Remote::connect).transpose()?;
    if let Some(v) = &args.vehicle {
        remote = remote.map(|r| r.with_vehicle(v)).transpose()?;
    }
    // A stored vehicle as the server names it exactly (NAME@VERSION).
    let vehicle =
        remote.as_ref().and_then(Remote::vehicle).map(str::to_string).or_else(|| args.vehicle.clone());
    let path = args.baseline.clone().unwrap_or_else(|| regress::baseline_path(&args.dir, vehicle.as_deref()));
    if args.content_hash {
        let hash = regress::content_hash(&args.dir, &path).map_err(|e| e.to_string())?;
        return Ok(Outcome { text: hash, code: 0, stored: None });
    }
    // The content judged: the scenarios and baseline as loaded (the baseline as written, when updated).
    let loaded = if path.exists() { regress::ContentFiles::read(&args.dir, &path).ok() } else { None };
    if let Some(c) = &args.controller {
        remote = remote.map(|r| r.with_controller(c)).transpose()?;
    }
    let suite = Suite::load(&args.dir).map_err(|e| e.to_string())?;
    let baseline = if path.exists() {
        let b = Baseline::load(&path).map_err(|e| e.to_string())?;
        b.check_vehicle(vehicle.as_deref(), &path).map_err(|e| CommandError::Input(e.to_string()))?;
        b
    } else if args.update_baseline {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        }
        // A vehicle's first baseline keeps the suite's tolerances, floors and robustness
        // entries (DIR/baseline.json's); its values are measured now.
        let shared = regress::baseline_path(&args.dir, None);
        let base = match (&vehicle, shared.exists()) {
            (Some(_), true) => Baseline::load(&shared).map_err(|e| e.to_string())?,
            _ => Baseline::default(),
        };
        Baseline { vehicle: vehicle.clone(), ..base }
    } else if let Some(v) = &vehicle {
        let server = args.server.as_deref().map(|u| format!(" --server {u}")).unwrap_or_default();
        return Err(CommandError::Input(format!(
            "suite '{}' has no baseline for vehicle {v} ({} does not exist): nothing to judge it \
             against; record one with hssv regress {} --vehicle {v}{server} --update-baseline",
            suite.name,
            path.display(),
            args.dir.display()
        )));
    } else {
        return Err(format!(
            "baseline {} not found: create it with hssv regress {} --update-baseline",
            path.display(),
            args.dir.display()
        )
        .into());
    };
    let mut jobs = jobs(&suite, &baseline);
    // Here every case flies the vehicle by its name or file; through a server it is swapped
    // in each submitted plan (and fetched for the predictions).
    if let (Some(v), None) = (&vehicle, &remote) {
        for j in &mut jobs.jobs {
            j.plan.config.vehicle.clone_from(v);
        }
    }
    if let Some(policy) = args.record {
        let r = policy.name();
        if remote.is_some() && policy != RecordPolicy::All {
            return Err(format!(
                "--record {r} with --server: the suite judges each case from its recording on the server, \
                 so every case is recorded there (use --record all or leave it out)"
            )
            .into());
        }
        for j in &mut jobs.jobs {
            j.plan.config.record = Some(policy);
        }
    }
    if remote.is_some() && args.out.is_some() {
        return Err(CommandError::Input(
            "--out records the cases run here; with --server they are recorded on the server".into(),
        ));
    }
    if let Some(dir) = &args.out {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    let total = jobs.jobs.len();
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(total as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template("{spinner} [{bar:40}] {pos}/{len} runs {elapsed}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar
    });
    let progress = |done: usize, _| {
        if let Some(b) = &bar {
            b.set_position(done as u64);
        }
    };
    // The one place the two paths differ: how each case's run is obtained.
    let runs = match &mut remote {
        None => execute_into(&suite, &jobs.jobs, args.threads, args.out.as_deref(), &progress),
        Some(r) => r.run(&suite, &jobs.jobs, &progress)?,
    };
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let (baseline, notes) = if args.update_baseline {
        let (b, notes) = baseline.updated(&suite, &runs);
        b.save(&path).map_err(|e| e.to_string())?;
        (b, notes)
    } else {
        (baseline, Vec::new())
    };
    let mut report = judge(&suite, &baseline, &path, &jobs, &runs);
    report.time_s = started.elapsed().as_secs_f64();
    report.updated = args.update_baseline;
    report.notes.extend(notes);
    let mut stored = None;
    if let Some(r) = &remote {
        let files = match loaded.filter(|_| !args.update_baseline) {
            Some(f) => f,
            None => regress::ContentFiles::read(&args.dir, &path).map_err(|e| e.to_string())?,
        };
        let hash = files.hash();
        let s = r.store(&report, &files)?;
        report.notes.push(format!("stored as suite run {} on {} (content {hash})", s.id, r.url()));
        if let Some(note) = &s.promotion_note {
            report.notes.push(format!("not a verification: {note}"));
        }
        stored = Some(s);
    }
    if let Some(p) = &args.junit {
        write(p, &junit::render(&report))?;
    }
    if let Some(p) = &args.report {
        write(p, &html::render(&report))?;
    }
    Ok(Outcome { text: report.to_text(), code: report.exit_code(), stored })
}

/// Runs the suite and prints its summary; returns what it gave (the exit code of its verdict).
pub fn run(args: &RegressArgs) -> Result<Outcome, CommandError> {
    use std::io::Write;
    let out = regress(args)?;
    let _ = writeln!(std::io::stdout(), "{}", out.text);
    Ok(out)
}
