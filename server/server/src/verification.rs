//! The verification suites of `[promotion]`: the only suites whose runs may move a controller
//! version's state, each pinned by the content hash of its scenarios and stored baseline
//! ([`regress::content_hash`]), and the standing of a suite run against them (docs/verdicts.md).

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// `[promotion]`: which suites may move a controller version's state (docs/verdicts.md).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PromotionConfig {
    /// `[[promotion.suites]]`, each pinned by its content hash.
    pub suites: Vec<PromotionSuite>,
}

/// Most verification suites one server names.
const MAX_PROMOTION_SUITES: usize = 64;

/// One verification suite: a folder of scenarios and its stored baseline, pinned by
/// [`regress::content_hash`] so that an edited scenario or baseline verifies nothing.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PromotionSuite {
    /// The suite's name, as `hssv regress` reports it (default: the folder's name).
    pub name: Option<String>,
    /// The suite folder.
    pub path: PathBuf,
    /// The baseline file (default PATH/baseline.json).
    pub baseline: Option<PathBuf>,
    /// `sha256:…` of the suite's scenarios and baseline (`hssv regress PATH --content-hash`).
    pub hash: String,
}

impl PromotionSuite {
    /// The suite's name: as configured, else its folder's.
    pub fn name(&self) -> String {
        self.name.clone().unwrap_or_else(|| {
            self.path.file_name().map_or_else(|| "suite".into(), |n| n.to_string_lossy().into_owned())
        })
    }

    /// The baseline file: as given, or PATH/baseline.json.
    pub fn baseline_path(&self) -> PathBuf {
        self.baseline.clone().unwrap_or_else(|| self.path.join("baseline.json"))
    }

    /// The hash of the suite's files as they are now, or why they cannot be read.
    pub fn current_hash(&self) -> Result<String, model::Error> {
        regress::content_hash(&self.path, &self.baseline_path())
    }

    /// Why the suite's files no longer are what its hash pins (None: they are).
    pub fn changed(&self) -> Option<String> {
        let name = self.name();
        match self.current_hash() {
            Ok(h) if h == self.hash => None,
            Ok(h) => Some(format!(
                "[promotion] suite '{name}' ({}, baseline {}) no longer matches its configured hash {}: \
                 its scenarios and baseline hash to {h}; review the change, then pin the new hash",
                self.path.display(),
                self.baseline_path().display(),
                self.hash
            )),
            Err(e) => Some(format!("[promotion] suite '{name}': {e}")),
        }
    }
}

impl PromotionConfig {
    /// The configured suites named `name` (one per baseline: a suite may be pinned once for each
    /// vehicle it verifies on).
    pub fn named<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a PromotionSuite> + 'a {
        self.suites.iter().filter(move |s| s.name() == name)
    }

    /// The configured names, for messages.
    pub fn names(&self) -> String {
        if self.suites.is_empty() {
            return "none is configured".into();
        }
        self.suites.iter().map(|s| format!("'{}'", s.name())).collect::<Vec<_>>().join(", ")
    }

    /// Checks each suite (a folder, its baseline, a unique name, a hash its files still have)
    /// and makes its paths absolute (the server may change folder).
    pub(crate) fn resolved(mut self) -> Result<Self, String> {
        if self.suites.len() > MAX_PROMOTION_SUITES {
            return Err(format!(
                "[promotion] names {} suites; at most {MAX_PROMOTION_SUITES}",
                self.suites.len()
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for s in &mut self.suites {
            let name = s.name();
            if name.trim().is_empty() || !seen.insert((name.clone(), s.baseline_path())) {
                return Err(format!(
                    "[promotion] suite '{name}' is unnamed or given twice with the same baseline; \
                     give each suite its own name, and each of its baselines one entry"
                ));
            }
            let hex = s.hash.strip_prefix("sha256:").unwrap_or_default();
            if hex.len() != 64 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(format!(
                    "[promotion] suite '{name}': hash must be sha256: and 64 hex digits, got '{}' \
                     (hssv regress {} --content-hash prints it)",
                    s.hash,
                    s.path.display()
                ));
            }
            if !s.path.is_dir() {
                return Err(format!(
                    "[promotion] suite '{name}': {} is not a folder of scenarios",
                    s.path.display()
                ));
            }
            let baseline = s.baseline_path();
            if !baseline.is_file() {
                return Err(format!(
                    "[promotion] suite '{name}': baseline {} does not exist",
                    baseline.display()
                ));
            }
            let abs = |p: &Path, what: &str| {
                p.canonicalize()
                    .map_err(|e| format!("[promotion] suite '{name}': {what} {}: {e}", p.display()))
            };
            s.baseline = Some(abs(&baseline, "baseline")?);
            s.path = abs(&s.path, "folder")?;
            s.name = Some(name);
            if let Some(why) = s.changed() {
                return Err(why);
            }
        }
        Ok(self)
    }
}

/// Whether a suite run may move controller states, and why not.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Standing {
    /// The hash of the scenarios and baseline the run was judged with, when known.
    pub content_hash: Option<String>,
    /// A configured verification suite judged with exactly its pinned content.
    pub promotes: bool,
    /// Why it is evidence only, when it is.
    pub note: Option<String>,
}

/// The standing of a run of suite `name` judged with content `judged` (its hash): it promotes
/// only when `name` is a `[promotion]` suite, `judged` is that suite's pinned hash, and the
/// configured files still hash to it. Reads the configured suite's files.
pub fn standing(config: &PromotionConfig, name: &str, judged: Option<&str>) -> Standing {
    let evidence = |why: String| Standing {
        content_hash: judged.map(str::to_string),
        promotes: false,
        note: Some(format!("{why}; stored as evidence, no controller's state changed")),
    };
    let pinned: Vec<&PromotionSuite> = config.named(name).collect();
    if pinned.is_empty() {
        return evidence(format!(
            "suite '{name}' is not a verification suite of this server ([promotion] suites: {})",
            config.names()
        ));
    }
    let Some(h) = judged else {
        return evidence(format!(
            "suite '{name}' was stored without the files it was judged with, so the server could not \
             compute their hash"
        ));
    };
    let Some(pinned) = pinned.iter().find(|p| p.hash == h) else {
        let hashes: Vec<&str> = pinned.iter().map(|p| p.hash.as_str()).collect();
        return evidence(format!(
            "suite '{name}' was judged with content {h}, not the configured {} (an edited scenario \
             or baseline, an ad-hoc baseline, or a vehicle it is not pinned for)",
            hashes.join(" or ")
        ));
    };
    if let Some(why) = pinned.changed() {
        return evidence(why);
    }
    Standing { content_hash: judged.map(str::to_string), promotes: true, note: None }
}
