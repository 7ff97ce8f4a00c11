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
                    .map_err(|e| e.to_string())
                    .and_then(|c| c.plan.validate(&limits).map(|()| c.plan).map_err(|e| e.to_string()))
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

/// The baseline of suite folder `dir` for a suite flown on `vehicle`: `DIR/baseline.json` for
/// each scenario's own vehicle, `DIR/baselines/VEHICLE.json` for one named (its characters
/// outside `[A-Za-z0-9@._-]` as `_`), so that each vehicle has its own.
pub fn baseline_path(dir: &Path, vehicle: Option<&str>) -> PathBuf {
    match vehicle {
        None => dir.join("baseline.json"),
        Some(v) => {
            let safe: String = v
                .chars()
                .map(
                    |c| if c.is_ascii_alphanumeric() || matches!(c, '@' | '.' | '_' | '-') { c } else { '_' },
                )
                .collect();
            dir.join("baselines").join(format!("{}.json", safe.trim_start_matches('.')))
        }
    }
}

/// Most scenario files one suite's content hash reads.
const MAX_HASHED_FILES: usize = 10_000;

/// The content hash of a suite as the promotion gate pins it (docs/verdicts.md): SHA-256 of a
/// manifest naming each `DIR/*.rhai` (sorted by file name) with its source's hash, then the
/// baseline file's hash. Any edit to a scenario or the baseline, or a scenario added or removed,
/// changes it; the library a scenario imports is not part of it.
pub fn content_hash(dir: &Path, baseline: &Path) -> Result<String> {
    Ok(ContentFiles::read(dir, baseline)?.hash())
}

/// The files a suite's content hash covers: each `DIR/*.rhai` by file name with its text, and the
/// baseline's text. What `hssv regress --server` sends with a judged suite, so that the server
/// computes the hash itself ([`ContentFiles::hash`]).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ContentFiles {
    pub scenarios: std::collections::BTreeMap<String, String>,
    pub baseline: String,
}

impl ContentFiles {
    /// The suite folder `dir`'s scenarios and the baseline file `baseline`, as they are now.
    pub fn read(dir: &Path, baseline: &Path) -> Result<Self> {
        let read =
            |p: &Path| std::fs::read(p).map_err(|source| Error::Io { path: p.display().to_string(), source });
        let entries =
            std::fs::read_dir(dir).map_err(|source| Error::Io { path: dir.display().to_string(), source })?;
        let mut scenarios = std::collections::BTreeMap::new();
        for e in entries {
            let p = e.map_err(|source| Error::Io { path: dir.display().to_string(), source })?.path();
            if p.is_file() && p.extension().is_some_and(|x| x == "rhai") {
                if scenarios.len() == MAX_HASHED_FILES {
                    return Err(config_err(format!(
                        "{}: more than {MAX_HASHED_FILES} scenarios to hash",
                        dir.display()
                    )));
                }
                let name = p.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
                scenarios.insert(name, String::from_utf8_lossy(&read(&p)?).into_owned());
            }
        }
        if scenarios.is_empty() {
            return Err(config_err(format!("{}: holds no .rhai scenarios", dir.display())));
        }
        Ok(Self { scenarios, baseline: String::from_utf8_lossy(&read(baseline)?).into_owned() })
    }

    /// Most scenarios a suite's content may hold.
    pub const MAX_SCENARIOS: usize = MAX_HASHED_FILES;

    /// The content hash: SHA-256 of a manifest naming each scenario (by file name, sorted) with
    /// its source's hash, then the baseline's hash.
    pub fn hash(&self) -> String {
        let mut manifest = String::from("hssv-suite 1\n");
        for (name, text) in &self.scenarios {
            manifest += &format!("scenario {name} {}\n", source_hash(text));
        }
        manifest += &format!("baseline {}\n", source_hash(&self.baseline));
        source_hash(&manifest)
    }
}

#[cfg(test)]
mod hash_tests {
    use super::content_hash;

    #[test]
    fn a_suites_content_hash_changes_with_any_scenario_or_its_baseline() {
        let dir = std::env::temp_dir().join(format!("hssv-suite-hash-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let (a, b) = (dir.join("a.rhai"), dir.join("baseline.json"));
        std::fs::write(&a, "settle(1.0);").unwrap();
        std::fs::write(&b, "{}").unwrap();
        let first = content_hash(&dir, &b).unwrap();
        assert!(first.starts_with("sha256:") && first.len() == 71, "{first}");
        assert_eq!(content_hash(&dir, &b).unwrap(), first, "the same content hashes the same");
        std::fs::write(&b, "{ }").unwrap();
        let edited = content_hash(&dir, &b).unwrap();
        assert_ne!(edited, first, "an edited baseline");
        std::fs::write(dir.join("b.rhai"), "settle(2.0);").unwrap();
        assert_ne!(content_hash(&dir, &b).unwrap(), edited, "a scenario added");
        std::fs::write(dir.join("notes.txt"), "x").unwrap();
        let with_notes = content_hash(&dir, &b).unwrap();
        std::fs::remove_file(dir.join("notes.txt")).unwrap();
        assert_eq!(content_hash(&dir, &b).unwrap(), with_notes, "only scenarios and the baseline count");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
