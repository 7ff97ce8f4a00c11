//! A suite: the `.rhai` scenarios of one folder (not its subfolders), compiled once.
//! A scenario that does not compile stays in the suite as an error of its own.

use model::error::{Error, Result, config_err};
use model::hash::source_hash;
use plan::{Plan, PlanLimits};
use scenario::{ScenarioOptions, compile_file};
use std::path::{Path, PathBuf};

/// One scenario file and what it compiled to.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// The file stem: the scenario's name in the baseline and the reports.
    pub name: String,
    pub path: PathBuf,
    /// The validated plan, or why there is none.
    pub plan: std::result::Result<Plan, String>,
    /// The source's content hash.
    pub hash: String,
}

impl Scenario {
    /// The concrete plans (one per sweep point); none when it did not compile.
    pub fn points(&self) -> Vec<Plan> {
        self.plan.as_ref().map(Plan::points).unwrap_or_default()
    }
}

/// The scenarios of a folder, sorted by name.
#[derive(Clone, Debug)]
pub struct Suite {
    /// The folder's name (`regression`).
    pub name: String,
    pub dir: PathBuf,
    pub scenarios: Vec<Scenario>,
}

impl Suite {
    /// Reads and compiles every `DIR/*.rhai`; an error when `dir` is not a folder or holds none.
    pub fn load(dir: &Path) -> Result<Self> {
        if !dir.is_dir() {
            return Err(config_err(format!("{}: not a folder of scenarios", dir.display())));
        }
        let entries =
            std::fs::read_dir(dir).map_err(|source| Error::Io { path: dir.display().to_string(), source })?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "rhai"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(config_err(format!("{}: holds no .rhai scenarios", dir.display())));
        }
        let limits = PlanLimits::default();
        let scenarios = files
            .into_iter()
            .map(|path| {
                let name = path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
                let source = std::fs::read_to_string(&path).unwrap_or_default();
                let plan = compile_file(&path, &ScenarioOptions::default())
                    .and_then(|c| c.plan.validate(&limits).map(|()| c.plan))
                    .map_err(|e| format!("{}: {e}", path.display()));
                Scenario { name, hash: source_hash(&source), path, plan }
            })
            .collect();
        let name = dir
            .canonicalize()
            .ok()
            .and_then(|d| d.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| "regression".into());
        Ok(Self { name, dir: dir.to_path_buf(), scenarios })
    }
}
