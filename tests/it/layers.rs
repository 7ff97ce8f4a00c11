//! The workspace's structure, checked so that a change that breaks it fails CI: every
//! crate depends only on the crates below it (the table in ARCHITECTURE.md), uses the
//! workspace lints, has no module cycle and keeps the invariants a tool can check (SQL and
//! Rhai each in one crate, sockets in the rig, the client and the server's listener only, no
//! clock in `model`, no file access in `plan`, no HTTP in `agents`); errors are typed across
//! crates (no public `Result<_, String>`, no `model::Error` variant of a crate above);
//! ARCHITECTURE.md names only what exists; the tests keep their habits (docs/testing.md: budgets
//! scaled, skips through `support`, "ended" by the API's predicate); and the repository cites
//! nothing a clone does not contain. A module
//! cycle is a circle of files whose
//! `crate::…` / `super::…` paths name one another; a parent's `mod` and `pub use` of its own
//! children are declarations, not edges.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The workspace crates each crate may depend on (normal and dev dependencies alike).
/// A new crate must be added here, and to ARCHITECTURE.md, with its place in the layers.
const ALLOWED: &[(&str, &[&str])] = &[
    ("api", &[]),
    // The HTTP client and the agent's side of the lease protocol: the API's types only.
    ("client", &["api"]),
    ("chart", &[]),
    ("model", &[]),
    ("plan", &["model"]),
    ("scenario", &["model", "plan"]),
    ("sim", &["model", "plan"]),
    ("record", &["model", "plan", "sim"]),
    ("rig", &["model", "plan", "sim"]),
    // The benchmarks and tests compile their plans from scenario scripts.
    ("campaign", &["model", "plan", "sim", "record", "rig", "scenario"]),
    ("regress", &["chart", "model", "plan", "scenario", "sim", "record", "campaign"]),
    ("identify", &["chart", "model", "plan", "sim", "record"]),
    // H∞ design: the model, its report's plots, and the maneuver it predicts (a campaign run).
    ("design", &["chart", "model", "plan", "scenario", "sim", "campaign"]),
    // The only crate with SQL: typed rows for the server (run status from the API, campaign
    // statistics of stored runs).
    ("store", &["api", "campaign"]),
    // The live fan-out and the Foxglove server: the API's messages and the runner's samples,
    // recordings' bodies and rig limits; no store and no server.
    ("live", &["api", "model", "plan", "sim", "record", "rig"]),
    // The agents' coordinator: leases and ends through the store, viewers through the live hub,
    // reports judged with the runner's crates; no server.
    ("agents", &["api", "model", "plan", "sim", "record", "rig", "campaign", "store", "live", "client"]),
    (
        "server",
        &[
            "api", "chart", "model", "plan", "scenario", "sim", "record", "rig", "campaign", "regress",
            "identify", "design", "store", "client", "live", "agents",
        ],
    ),
    (
        "hssv",
        &[
            "api", "model", "plan", "scenario", "sim", "record", "rig", "campaign", "regress", "identify",
            "design", "server", "client",
        ],
    ),
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Every package of the workspace: its name and folder (the root package is `hssv`).
fn packages() -> Vec<(String, PathBuf)> {
    // The workspace's folders of crates (the root package is the binary): the runner's and the server's.
    let mut dirs = vec![root()];
    for group in ["runner", "server"] {
        let mut crates: Vec<PathBuf> = std::fs::read_dir(root().join(group))
            .unwrap_or_else(|e| panic!("{group}/ is readable: {e}"))
            .map(|e| e.expect("a folder entry").path())
            .filter(|p| p.join("Cargo.toml").is_file())
            .collect();
        crates.sort();
        dirs.extend(crates);
    }
    dirs.into_iter()
        .map(|d| {
            let manifest = manifest(&d);
            let name = manifest["package"]["name"].as_str().expect("package.name").to_string();
            (name, d)
        })
        .collect()
}

fn manifest(dir: &Path) -> toml::Table {
    let text = std::fs::read_to_string(dir.join("Cargo.toml")).expect("Cargo.toml is readable");
    text.parse().unwrap_or_else(|e| panic!("{}/Cargo.toml: {e}", dir.display()))
}

/// The workspace crates (path dependencies) a manifest names, with the table they are in.
fn path_dependencies(m: &toml::Table) -> Vec<(String, &'static str)> {
    let mut out = Vec::new();
    for table in ["dependencies", "dev-dependencies", "build-dependencies"] {
        if let Some(deps) = m.get(table).and_then(|t| t.as_table()) {
            for (name, spec) in deps {
                if spec.get("path").is_some() {
                    out.push((name.clone(), table));
                }
            }
        }
    }
    out
}

#[test]
fn every_crate_depends_only_on_the_layers_below_it() {
    let allowed: BTreeMap<&str, &[&str]> = ALLOWED.iter().copied().collect();
    let mut problems = Vec::new();
    for (name, dir) in packages() {
        let Some(may) = allowed.get(name.as_str()) else {
            problems.push(format!("crate `{name}` is not in the layer table of tests/it/layers.rs"));
            continue;
        };
        for (dep, table) in path_dependencies(&manifest(&dir)) {
            if !may.contains(&dep.as_str()) {
                problems.push(format!("`{name}` may not depend on `{dep}` ([{table}])"));
            }
        }
    }
    assert!(problems.is_empty(), "crate layers broken:\n{}", problems.join("\n"));
}

#[test]
fn every_crate_uses_the_workspace_lints() {
    let missing: Vec<String> = packages()
        .into_iter()
        .filter(|(_, dir)| {
            let m = manifest(dir);
            m.get("lints").and_then(|l| l.get("workspace")).and_then(|w| w.as_bool()) != Some(true)
        })
        .map(|(name, _)| name)
        .collect();
    assert!(missing.is_empty(), "crates without `[lints] workspace = true`: {missing:?}");
}

/// One crate's module files: module path ("" for the crate root, "a::b") → source text.
fn modules(src: &Path) -> BTreeMap<String, String> {
    fn walk(dir: &Path, src: &Path, out: &mut BTreeMap<String, String>) {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
            .expect("source folder is readable")
            .map(|e| e.expect("entry").path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                walk(&p, src, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                let rel = p.strip_prefix(src).expect("under src").with_extension("");
                let mut parts: Vec<String> = rel.iter().map(|s| s.to_string_lossy().into_owned()).collect();
                if matches!(parts.last().map(String::as_str), Some("mod" | "lib" | "main")) {
                    parts.pop();
                }
                let text = std::fs::read_to_string(&p).expect("source is readable");
                out.insert(parts.join("::"), text);
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(src, src, &mut out);
    out
}

/// The code of a file without its comments (line and doc comments), so paths in prose
/// are not edges.
fn code_of(text: &str) -> String {
    text.lines().map(|l| l.split("//").next().unwrap_or("")).collect::<Vec<_>>().join("\n")
}

/// The paths a file names that start with `crate::` or `super::`, each as segments
/// relative to the crate root; `use crate::{a::X, b}` yields one path per item.
fn paths_in(module: &str, code: &str) -> Vec<Vec<String>> {
    let here: Vec<String> =
        if module.is_empty() { vec![] } else { module.split("::").map(String::from).collect() };
    let bytes = code.as_bytes();
    let mut out = Vec::new();
    let ident = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    let mut i = 0;
    while i < bytes.len() {
        let start_ok = i == 0 || !ident(bytes[i - 1]) && bytes[i - 1] != b':';
        let rest = &bytes[i..];
        let kw = if rest.starts_with(b"crate::") {
            Some("crate")
        } else if rest.starts_with(b"super::") {
            Some("super")
        } else {
            None
        };
        let Some(kw) = kw.filter(|_| start_ok) else {
            i += 1;
            continue;
        };
        // Read `kw::seg::seg…`, stopping at a group `{…}`.
        let mut j = i + kw.len();
        let mut segs: Vec<String> = vec![kw.to_string()];
        while code[j..].starts_with("::") {
            j += 2;
            let s = j;
            while j < bytes.len() && ident(bytes[j]) {
                j += 1;
            }
            if s == j {
                break;
            }
            segs.push(code[s..j].to_string());
        }
        let mut base = if kw == "crate" { vec![] } else { here[..here.len().saturating_sub(1)].to_vec() };
        let mut tail: Vec<String> = Vec::new();
        for s in &segs[1..] {
            if s == "super" && tail.is_empty() {
                base.pop();
            } else {
                tail.push(s.clone());
            }
        }
        if code[j..].starts_with('{') {
            let end = code[j..].find('}').map_or(code.len(), |e| j + e);
            for item in code[j + 1..end].split(',') {
                let item: Vec<String> = item
                    .trim()
                    .split("::")
                    .map(str::trim)
                    .filter(|s| !s.is_empty())
                    .map(String::from)
                    .collect();
                out.push(base.iter().chain(&tail).chain(&item).cloned().collect());
            }
            j = end;
        } else {
            out.push(base.iter().chain(&tail).cloned().collect());
        }
        i = j.max(i + 1);
    }
    out
}

/// The module file a path lands in: the longest prefix of it that is a module.
fn resolve<'a>(path: &[String], modules: &'a BTreeMap<String, String>) -> Option<&'a str> {
    (0..=path.len()).rev().find_map(|n| modules.get_key_value(&path[..n].join("::")).map(|(k, _)| k.as_str()))
}

/// The module cycles of one crate, each as the modules on it.
fn module_cycles(src: &Path) -> Vec<Vec<String>> {
    let modules = modules(src);
    let mut edges: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for (m, text) in &modules {
        let code = code_of(text);
        let to = edges.entry(m.as_str()).or_default();
        for p in paths_in(m, &code) {
            if let Some(t) = resolve(&p, &modules)
                && t != m
            {
                to.insert(t);
            }
        }
    }
    // Tarjan's strongly connected components; every component of two or more is a cycle.
    struct State<'a> {
        index: BTreeMap<&'a str, usize>,
        low: BTreeMap<&'a str, usize>,
        stack: Vec<&'a str>,
        on: BTreeSet<&'a str>,
        cycles: Vec<Vec<String>>,
    }
    fn visit<'a>(v: &'a str, edges: &BTreeMap<&'a str, BTreeSet<&'a str>>, s: &mut State<'a>) {
        let n = s.index.len();
        s.index.insert(v, n);
        s.low.insert(v, n);
        s.stack.push(v);
        s.on.insert(v);
        for &w in edges.get(v).into_iter().flatten() {
            if !s.index.contains_key(w) {
                visit(w, edges, s);
                let lw = s.low[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(lw);
            } else if s.on.contains(w) {
                let iw = s.index[w];
                let lv = s.low.get_mut(v).expect("visited");
                *lv = (*lv).min(iw);
            }
        }
        if s.low[v] == s.index[v] {
            let mut comp = Vec::new();
            while let Some(w) = s.stack.pop() {
                s.on.remove(w);
                comp.push(if w.is_empty() { "<root>".to_string() } else { w.to_string() });
                if w == v {
                    break;
                }
            }
            if comp.len() > 1 {
                comp.sort();
                s.cycles.push(comp);
            }
        }
    }
    let mut s = State {
        index: BTreeMap::new(),
        low: BTreeMap::new(),
        stack: Vec::new(),
        on: BTreeSet::new(),
        cycles: Vec::new(),
    };
    for &v in edges.keys() {
        if !s.index.contains_key(v) {
            visit(v, &edges, &mut s);
        }
    }
    s.cycles
}

#[test]
fn no_crate_has_a_module_cycle() {
    let mut found = Vec::new();
    for (name, dir) in packages() {
        for cycle in module_cycles(&dir.join("src")) {
            found.push(format!("{name}: {}", cycle.join(" ↔ ")));
        }
    }
    assert!(found.is_empty(), "module cycles:\n{}", found.join("\n"));
}

#[test]
fn the_cycle_finder_sees_a_cycle() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("layers-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("a")).unwrap();
    std::fs::write(dir.join("lib.rs"), "mod a;\nmod b;\nmod c;\n").unwrap();
    std::fs::write(dir.join("a/mod.rs"), "mod inner;\nuse crate::b::B;\n").unwrap();
    std::fs::write(dir.join("a/inner.rs"), "// crate::c::C in a comment is no edge\nuse super::super::c;\n")
        .unwrap();
    std::fs::write(dir.join("b.rs"), "pub struct B;\nuse crate::{c::C, a};\n").unwrap();
    std::fs::write(dir.join("c.rs"), "pub struct C;\n").unwrap();
    assert_eq!(module_cycles(&dir), vec![vec!["a".to_string(), "b".to_string()]]);
    std::fs::write(dir.join("b.rs"), "pub struct B;\nuse crate::c::C;\n").unwrap();
    assert!(module_cycles(&dir).is_empty());
    let _ = std::fs::remove_dir_all(&dir);
}

/// The files a person who clones the repository reads: everything but build output,
/// dependencies, lock files and vendored code.
fn repository_files() -> Vec<PathBuf> {
    const SKIP_DIRS: &[&str] = &["target", ".git", "node_modules", "data", "artifacts", "vendor"];
    const SKIP_FILES: &[&str] = &["Cargo.lock", "package-lock.json"];
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(dir) else { return };
        for e in entries.flatten() {
            let p = e.path();
            let name = e.file_name().to_string_lossy().into_owned();
            if p.is_dir() {
                if !SKIP_DIRS.contains(&name.as_str()) && !name.starts_with('.') || name == ".ci" {
                    walk(&p, out);
                }
            } else if !SKIP_FILES.contains(&name.as_str()) {
                out.push(p);
            }
        }
    }
    let mut out = Vec::new();
    walk(&root(), &mut out);
    out.sort();
    out
}

/// Whether `line` cites an issue by number: the word followed by a number anywhere, or a
/// `#` followed by a number in a comment of a code file (`comment` holds its markers).
fn cites_an_issue(line: &str, comment: &[&str]) -> bool {
    let lower = line.to_lowercase();
    let digit_after = |s: &str, pat: &str| {
        s.match_indices(pat).any(|(i, _)| {
            s[i + pat.len()..].trim_start_matches('#').starts_with(|c: char| c.is_ascii_digit())
        })
    };
    if digit_after(&lower, "issue ") || digit_after(&lower, "issues ") {
        return true;
    }
    let t = line.trim_start();
    comment.iter().any(|m| t.starts_with(m)) && digit_after(line, " #")
}

/// The comment markers of a file, by extension (none for prose).
fn comment_markers(p: &Path) -> &'static [&'static str] {
    match p.extension().and_then(|e| e.to_str()).unwrap_or("") {
        "rs" | "js" | "mjs" | "css" => &["//", "/*", "* "],
        "toml" | "sh" | "py" => &["# "],
        "sql" => &["-- "],
        "rhai" => &["//"],
        _ if p.parent().and_then(Path::file_name).is_some_and(|d| d == "scripts" || d == ".ci") => &["# "],
        _ => &[],
    }
}

#[test]
fn the_repository_cites_nothing_outside_itself() {
    // Built from parts so that this file does not find itself.
    let outside = [
        ["..", "/shared"].concat(),
        ["CONTRACT", ".md"].concat(),
        ["hssv-model", ".md"].concat(),
        ["spec", " §"].concat(),
    ];
    let mut found = Vec::new();
    for p in repository_files() {
        let Ok(text) = std::fs::read_to_string(&p) else { continue };
        let rel = p.strip_prefix(root()).unwrap_or(&p).display().to_string();
        // Applied migrations are immutable (each database stores their checksums), so their
        // first comments stay as written.
        if rel == "tests/it/layers.rs" || rel.starts_with("migrations/") {
            continue;
        }
        let markers = comment_markers(&p);
        for (i, line) in text.lines().enumerate() {
            if let Some(o) = outside.iter().find(|o| line.contains(o.as_str())) {
                found.push(format!("{rel}:{}: cites {o}: {}", i + 1, line.trim()));
            } else if cites_an_issue(line, markers) {
                found.push(format!("{rel}:{}: cites an issue by number: {}", i + 1, line.trim()));
            }
        }
    }
    assert!(
        found.is_empty(),
        "references a clone cannot follow (name the concept, or cite docs/model.md §N):\n{}",
        found.join("\n")
    );
}

#[test]
fn an_issue_number_is_recognised() {
    let word = ["iss", "ue"].concat();
    let rs = comment_markers(Path::new("a.rs"));
    assert!(cites_an_issue(&format!("//! Access control ({word} 6): tokens"), rs));
    assert!(cites_an_issue(&format!("see {}s 3, 4", word.to_uppercase()), &[]));
    assert!(cites_an_issue(&["// fixed in #", "12"].concat(), rs));
    assert!(!cites_an_issue("    color: #222;", comment_markers(Path::new("a.css"))));
    assert!(!cites_an_issue(&format!("let {word} = 5; // the {word} of the day"), rs));
}

/// A thing only some crates may use: its dependency names (`name` or `name/feature`) and the
/// code that would use it. An owner is a crate (`rig`) or one file of it (`server/listen.rs`).
struct Owned {
    what: &'static str,
    owners: &'static [&'static str],
    deps: &'static [&'static str],
    code: &'static [&'static str],
}

/// ARCHITECTURE.md's "the only crate with …" invariants.
const OWNED: &[Owned] = &[
    Owned { what: "SQL (sqlx)", owners: &["store"], deps: &["sqlx"], code: &["sqlx::"] },
    Owned { what: "Rhai", owners: &["scenario"], deps: &["rhai"], code: &["rhai::"] },
    // A socket: the rig's links, the server's listener, the client's connection to a server.
    // Addresses (`std::net::SocketAddr`, `IpAddr`) are values, not sockets.
    Owned {
        what: "sockets",
        owners: &["rig", "client", "server/listen.rs", "server/lib.rs"],
        deps: &["tokio/net", "socket2", "mio", "tokio-modbus"],
        code: &[
            "UdpSocket",
            "TcpStream",
            "TcpListener",
            "UnixStream",
            "UnixListener",
            "UnixDatagram",
            "tokio::net",
        ],
    },
];

/// What one crate may not use at all, but in the files named: ARCHITECTURE.md's "no …".
struct Banned {
    krate: &'static str,
    what: &'static str,
    deps: &'static [&'static str],
    code: &'static [&'static str],
    except: &'static [&'static str],
}

const BANNED: &[Banned] = &[
    Banned {
        krate: "model",
        what: "a clock",
        deps: &["jiff", "chrono", "time"],
        code: &["SystemTime", "Instant::now", "jiff::"],
        // The report's stamp: the time and the host it was made on.
        except: &["provenance.rs"],
    },
    // The plan's files (its vehicle and controller) are read through `model`'s loaders.
    Banned {
        krate: "plan",
        what: "files of its own",
        deps: &[],
        code: &["std::fs", "fs::", "File::", "OpenOptions"],
        except: &[],
    },
    // The coordinator answers the server's handlers: it routes and serves nothing itself.
    Banned {
        krate: "agents",
        what: "HTTP",
        deps: &["axum", "hyper"],
        code: &["axum::", "hyper::"],
        except: &[],
    },
];

/// Whether `owner` ("crate" or "crate/file.rs") covers the crate `name`, or its `file` when given.
fn owns(owner: &str, name: &str, file: Option<&str>) -> bool {
    match owner.split_once('/') {
        None => owner == name,
        Some((krate, f)) => krate == name && file.is_some_and(|x| x == f),
    }
}

/// Every dependency of a manifest (normal, dev and build), as its name and as
/// `name/feature` for each feature it enables.
fn dependency_names(m: &toml::Table) -> Vec<String> {
    ["dependencies", "dev-dependencies", "build-dependencies"]
        .iter()
        .filter_map(|t| m.get(*t).and_then(|t| t.as_table()))
        .flatten()
        .flat_map(|(name, spec)| {
            let features = spec.get("features").and_then(|f| f.as_array()).into_iter().flatten();
            std::iter::once(name.clone())
                .chain(features.filter_map(|f| f.as_str()).map(|f| format!("{name}/{f}")))
                .collect::<Vec<_>>()
        })
        .collect()
}

/// Whether `code` names `pat` as a path or word of its own (not the tail of a longer name).
fn mentions(code: &str, pat: &str) -> bool {
    code.match_indices(pat)
        .any(|(i, _)| !code[..i].chars().next_back().is_some_and(|c| c.is_ascii_alphanumeric() || c == '_'))
}

/// The library code of a crate (its `src/`), file by file: path relative to `src/` → code
/// without comments.
fn source_files(dir: &Path) -> Vec<(String, String)> {
    let src = dir.join("src");
    let mut out: Vec<(String, String)> = Vec::new();
    fn walk(d: &Path, src: &Path, out: &mut Vec<(String, String)>) {
        let Ok(entries) = std::fs::read_dir(d) else { return };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, src, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let rel = p.strip_prefix(src).unwrap_or(&p).display().to_string();
                out.push((rel, code_of(&text)));
            }
        }
    }
    walk(&src, &src, &mut out);
    out.sort();
    out
}

/// Where the crate-level invariants do not hold, one line each.
fn invariant_problems(packages: &[(String, PathBuf)]) -> Vec<String> {
    let mut problems = Vec::new();
    for (name, dir) in packages {
        let deps = dependency_names(&manifest(dir));
        let files = source_files(dir);
        for o in OWNED.iter().filter(|o| !o.owners.iter().any(|w| owns(w, name, None))) {
            let alone = o.owners.join("`, `");
            // A crate some of whose files own it may name the dependency.
            let partly = o.owners.iter().any(|w| w.split('/').next() == Some(name.as_str()));
            for d in o.deps.iter().filter(|d| !partly && deps.iter().any(|x| x == *d)) {
                problems.push(format!("`{name}` depends on {d}: {} only in `{alone}`", o.what));
            }
            for (file, code) in files.iter().filter(|(f, _)| !o.owners.iter().any(|w| owns(w, name, Some(f))))
            {
                if let Some(pat) = o.code.iter().find(|p| mentions(code, p)) {
                    problems.push(format!("{name}/src/{file} uses {pat}: {} only in `{alone}`", o.what));
                }
            }
        }
        for b in BANNED.iter().filter(|b| b.krate == name) {
            for d in b.deps.iter().filter(|d| deps.iter().any(|x| x == *d)) {
                problems.push(format!("`{name}` depends on {d}: `{name}` may not use {}", b.what));
            }
            for (file, code) in files.iter().filter(|(f, _)| !b.except.contains(&f.as_str())) {
                if let Some(pat) = b.code.iter().find(|p| mentions(code, p)) {
                    problems.push(format!("{name}/src/{file} uses {pat}: `{name}` may not use {}", b.what));
                }
            }
        }
    }
    problems
}

#[test]
fn each_crate_keeps_its_stated_invariants() {
    let problems = invariant_problems(&packages());
    assert!(problems.is_empty(), "ARCHITECTURE.md's invariants broken:\n{}", problems.join("\n"));
}

#[test]
fn the_invariant_checker_sees_sql_rhai_sockets_a_clock_and_files_where_they_do_not_belong() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("invariants-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let krate = |name: &str, deps: &str, files: &[(&str, &str)]| {
        let d = dir.join(name);
        std::fs::create_dir_all(d.join("src")).unwrap();
        std::fs::write(d.join("Cargo.toml"), format!("[package]\nname = \"{name}\"\n[dependencies]\n{deps}"))
            .unwrap();
        for (f, text) in files {
            std::fs::write(d.join("src").join(f), text).unwrap();
        }
        (name.to_string(), d)
    };
    let clean = vec![
        krate("store", "sqlx = \"0.9\"\n", &[("lib.rs", "use sqlx::AnyPool;\n")]),
        krate("rig", "", &[("lib.rs", "use std::net::UdpSocket;\n")]),
        krate(
            "model",
            "",
            &[("lib.rs", "// no SystemTime here\n"), ("provenance.rs", "std::time::SystemTime::now();\n")],
        ),
        krate(
            "server",
            "tokio = { version = \"1\", features = [\"net\"] }\n",
            &[
                ("lib.rs", "// sqlx:: in a comment is no use\nuse mysqlx::X;\n"),
                ("listen.rs", "use tokio::net::TcpListener;\n"),
                ("config.rs", "use std::net::SocketAddr;\n"),
            ],
        ),
        krate("client", "", &[("lib.rs", "let s = tokio::net::TcpStream::connect(a);\n")]),
        krate("plan", "", &[("limits.rs", "model::controller::Controller::load(name);\n")]),
        krate("agents", "", &[("lib.rs", "use live::Hub;\n")]),
    ];
    assert_eq!(invariant_problems(&clean), Vec::<String>::new());

    let _ = std::fs::remove_dir_all(&dir);
    let broken = vec![
        krate(
            "server",
            "sqlx = \"0.9\"\n",
            &[("lib.rs", "use sqlx::AnyPool;\n"), ("queue.rs", "let s = std::net::TcpStream::connect(a);\n")],
        ),
        krate("campaign", "rhai = \"1\"\n", &[("lib.rs", "let s = std::net::UdpSocket::bind(a);\n")]),
        krate("model", "jiff = \"0.2\"\n", &[("lib.rs", "let t = std::time::Instant::now();\n")]),
        krate("sim", "tokio = { version = \"1\", features = [\"net\"] }\n", &[]),
        krate("plan", "", &[("limits.rs", "let text = std::fs::read_to_string(p);\n")]),
        krate("agents", "axum = \"0.8\"\n", &[("lib.rs", "use axum::Router;\n")]),
    ];
    let problems = invariant_problems(&broken);
    let has = |s: &str| problems.iter().any(|p| p.contains(s));
    assert!(has("`server` depends on sqlx"), "{problems:#?}");
    assert!(has("server/src/lib.rs uses sqlx::"), "{problems:#?}");
    assert!(has("`campaign` depends on rhai"), "{problems:#?}");
    assert!(has("campaign/src/lib.rs uses UdpSocket"), "{problems:#?}");
    assert!(has("`model` depends on jiff"), "{problems:#?}");
    assert!(has("model/src/lib.rs uses Instant::now"), "{problems:#?}");
    assert!(has("server/src/queue.rs uses TcpStream"), "{problems:#?}");
    assert!(has("`sim` depends on tokio/net"), "{problems:#?}");
    assert!(has("plan/src/limits.rs uses std::fs"), "{problems:#?}");
    assert!(has("`agents` depends on axum"), "{problems:#?}");
    assert!(has("agents/src/lib.rs uses axum::"), "{problems:#?}");
    assert_eq!(problems.len(), 11, "{problems:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The design decisions ARCHITECTURE.md lists (the numbered items under its heading).
fn listed_decisions(doc: &str) -> BTreeSet<u32> {
    let mut listed = BTreeSet::new();
    let mut inside = false;
    for line in doc.lines() {
        if line.starts_with("## ") {
            inside = line.trim() == "## Design decisions";
        } else if inside && let Some((n, _)) = line.split_once(". **") {
            listed.extend(n.trim().parse::<u32>().ok());
        }
    }
    listed
}

/// The numbers of every "design decision N" in `text` (any case).
fn cited_decisions(text: &str) -> Vec<u32> {
    let lower = text.to_lowercase();
    lower
        .match_indices("design decision ")
        .filter_map(|(i, m)| {
            let rest = &lower[i + m.len()..];
            let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
            digits.parse().ok()
        })
        .collect()
}

/// Whether a backticked word of ARCHITECTURE.md is a path in the repository (rather than an
/// URL path, a placeholder, a command, a MIME type or a Rust path).
fn is_repository_path(w: &str) -> bool {
    const EXTENSIONS: &[&str] =
        &[".rs", ".md", ".toml", ".sql", ".js", ".mjs", ".json", ".rhai", ".css", ".html"];
    let looks_like_path = w.contains('/') || EXTENSIONS.iter().any(|e| w.ends_with(e));
    let placeholder = |seg: &str| {
        seg.len() > 1 && seg.chars().all(|c| c.is_ascii_uppercase() || c == '_')
            || !seg.is_empty() && seg.chars().all(|c| c.is_ascii_digit())
    };
    looks_like_path
        && !w.starts_with(['/', '.'])
        && !w.contains([' ', '*', '{', '$', '?', '='])
        && !w.contains("::")
        && !w.starts_with("application/")
        && !w.starts_with("text/")
        && !w.split(['/', '.']).any(placeholder)
}

/// A backticked `Type::function` as (type, function), e.g. `SimConfig::for_vehicle`.
fn type_function(w: &str) -> Option<(&str, &str)> {
    let (t, f) = w.split_once("::")?;
    let ident = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
    (t.starts_with(|c: char| c.is_ascii_uppercase())
        && f.starts_with(|c: char| c.is_ascii_lowercase())
        && ident(t)
        && ident(f))
    .then_some((t, f))
}

/// What ARCHITECTURE.md (`doc`, of the repository at `root`) names that does not exist:
/// a backticked path that resolves nowhere, a `Type::function` that no crate defines, a
/// `-p NAME` that is no package, a design decision it cites but does not list. In a crate's section (`### \`runner/sim\``) a
/// relative path is that crate's (its folder or its `src/`), elsewhere the repository's,
/// a crate's `src/`, or one of the folders the map describes.
fn architecture_problems(root: &Path, doc: &str, packages: &[(String, PathBuf)]) -> Vec<String> {
    let mut problems = Vec::new();
    let listed = listed_decisions(doc);
    let code: String = packages.iter().flat_map(|(_, d)| source_files(d)).map(|(_, c)| c + "\n").collect();
    let defines = |t: &str, f: &str| {
        ["struct ", "enum ", "trait ", "type "].iter().any(|k| mentions(&code, &format!("{k}{t}")))
            && mentions(&code, &format!("fn {f}"))
    };
    let mut section: Option<PathBuf> = None;
    for (i, line) in doc.lines().enumerate() {
        let at = i + 1;
        if let Some(h) = line.strip_prefix('#') {
            let first = h.split('`').nth(1).filter(|_| h.starts_with("## `"));
            section = first.map(|c| root.join(c)).filter(|d| d.join("Cargo.toml").is_file());
            if line.starts_with("### `") && section.is_none() && !line.contains("root package") {
                problems.push(format!("line {at}: the section {line:?} names no crate folder"));
            }
        }
        for n in cited_decisions(line) {
            if !listed.contains(&n) {
                problems.push(format!("line {at}: cites design decision {n}, which is not listed"));
            }
        }
        for (j, _) in line.match_indices("-p ") {
            let name: String = line[j + 3..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '-')
                .collect();
            if !name.is_empty() && !packages.iter().any(|(p, _)| *p == name) {
                problems.push(format!("line {at}: `-p {name}`: no package has that name"));
            }
        }
        for (t, f) in line.split('`').skip(1).step_by(2).filter_map(type_function) {
            if !defines(t, f) {
                problems.push(format!("line {at}: `{t}::{f}`: no crate defines {t} with a fn {f}"));
            }
        }
        for w in line.split('`').skip(1).step_by(2).filter(|w| is_repository_path(w)) {
            let w = w.trim_end_matches('/');
            let bases: Vec<PathBuf> = match &section {
                Some(c) => vec![c.clone(), c.join("src"), root.to_path_buf()],
                None => std::iter::once(root.to_path_buf())
                    .chain(packages.iter().map(|(_, d)| d.join("src")))
                    .chain(["web-ui", "docs", "migrations", "tests/dashboard"].iter().map(|f| root.join(f)))
                    .collect(),
            };
            if !bases.iter().any(|b| b.join(w).exists()) {
                let place = section.as_ref().map_or("the repository".to_string(), |c| {
                    c.strip_prefix(root).unwrap_or(c).display().to_string()
                });
                problems.push(format!("line {at}: `{w}` is not in {place}"));
            }
        }
    }
    problems
}

#[test]
fn architecture_md_names_only_what_exists() {
    let doc = std::fs::read_to_string(root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md is readable");
    let mut problems = architecture_problems(&root(), &doc, &packages());
    // The code cites the same decisions by number.
    let listed = listed_decisions(&doc);
    for p in repository_files().iter().filter(|p| p.extension().is_some_and(|e| e == "rs" || e == "md")) {
        let Ok(text) = std::fs::read_to_string(p) else { continue };
        for n in cited_decisions(&text).into_iter().filter(|n| !listed.contains(n)) {
            let rel = p.strip_prefix(root()).unwrap_or(p).display();
            problems.push(format!("{rel}: cites design decision {n}, which ARCHITECTURE.md does not list"));
        }
    }
    assert!(problems.is_empty(), "ARCHITECTURE.md is not true:\n{}", problems.join("\n"));
}

#[test]
fn the_architecture_checker_sees_a_moved_file_an_unknown_package_and_an_unlisted_decision() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("architecture-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("runner/sim/src/plant")).unwrap();
    std::fs::write(dir.join("runner/sim/Cargo.toml"), "[package]\nname = \"sim\"\n").unwrap();
    std::fs::write(
        dir.join("runner/sim/src/engine.rs"),
        "pub struct Engine;\nimpl Engine { pub fn fly() {} }\n",
    )
    .unwrap();
    std::fs::create_dir_all(dir.join("src")).unwrap();
    std::fs::write(dir.join("src/cli.rs"), "").unwrap();
    let packages = vec![("sim".to_string(), dir.join("runner/sim"))];
    let good = "## Design decisions\n1. **One.** text\n2. **Two.** text\n\n## Code map\n\
                ### `runner/sim` — the loop\n`engine.rs` and `plant/`, `src/cli.rs`; `runs/ID/NAME.mcap` and\n\
                `/api/v1/live`, `application/json`, `a::b/c`. Design decision 2. `cargo test -p sim`.\n\
                `Engine::fly` flies.\n";
    assert_eq!(architecture_problems(&dir, good, &packages), Vec::<String>::new());
    let bad = good
        .replace("`engine.rs`", "`cli.rs`")
        .replace("Design decision 2", "design decision 7")
        .replace("-p sim", "-p simulator")
        .replace("Engine::fly", "Engine::sim_defaults");
    let problems = architecture_problems(&dir, &bad, &packages);
    assert_eq!(problems.len(), 4, "{problems:#?}");
    assert!(problems.iter().any(|p| p.contains("`Engine::sim_defaults`")), "{problems:#?}");
    assert!(problems[0].contains("`cli.rs` is not in runner/sim"), "{problems:#?}");
    assert!(problems.iter().any(|p| p.contains("design decision 7")), "{problems:#?}");
    assert!(problems.iter().any(|p| p.contains("-p simulator")), "{problems:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The `it` binary's test files: path relative to the root → text.
fn it_files() -> Vec<(String, String)> {
    fn walk(d: &Path, out: &mut Vec<(String, String)>) {
        let Ok(entries) = std::fs::read_dir(d) else { return };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(&p, out);
            } else if p.extension().is_some_and(|x| x == "rs") {
                let rel = p.strip_prefix(root()).unwrap_or(&p).display().to_string();
                out.push((rel, std::fs::read_to_string(&p).unwrap_or_default()));
            }
        }
    }
    let mut out = Vec::new();
    walk(&root().join("tests/it"), &mut out);
    out.sort();
    out
}

/// Where the tests break their own habits (docs/testing.md, "Time budgets, waits and skips"),
/// one line each: a pass bound on time that `HSSV_TEST_SLACK` does not scale, the factor or a
/// skip read or printed outside `support`, a spelled-out "has it ended" list that misses a final
/// status.
fn habit_problems(files: &[(String, String)]) -> Vec<String> {
    // Built from parts so that this file's own patterns are not findings.
    let slack_var = ["\"HSSV_TEST", "_SLACK\""].concat();
    let skip_line = ["\"SKIP", "PED"].concat();
    let support = "tests/it/support/mod.rs";
    let mut problems = Vec::new();
    for (file, text) in files {
        let code = code_of(text);
        let line_of = |at: usize| code[..at].matches('\n').count() + 1;
        for pat in ["< Duration::from", "<= Duration::from"] {
            for (at, _) in code.match_indices(pat) {
                // The statement the comparison is in: back to the previous `;`, `{` or `}`.
                let start = code[..at].rfind([';', '{', '}']).map_or(0, |i| i + 1);
                if code[start..at].contains("assert") {
                    problems.push(format!(
                        "{file}:{}: a time bound asserted without `support::budget` (HSSV_TEST_SLACK)",
                        line_of(at)
                    ));
                }
            }
        }
        if file != support {
            for (what, pat) in
                [("reads HSSV_TEST_SLACK itself", &slack_var), ("prints a skip itself", &skip_line)]
            {
                for (at, _) in code.match_indices(pat.as_str()) {
                    problems.push(format!("{file}:{}: {what}; use `support`'s", line_of(at)));
                }
            }
        }
        for (i, line) in code.lines().enumerate() {
            let spelled = |s: &str| line.contains(&format!("\"{s}\""));
            let finals = api::enums::RunStatus::FINAL;
            let listed = finals.iter().filter(|s| spelled(s.as_str())).count();
            // Three or more spelled out is a "has it ended" test; fewer, an expected outcome.
            if line.contains('|') && listed >= 3 && listed < finals.len() {
                problems.push(format!(
                    "{file}:{}: a list of final statuses without all of them; use `RunStatus::is_final`",
                    i + 1
                ));
            }
        }
    }
    problems
}

#[test]
fn the_tests_keep_their_habits() {
    let files: Vec<(String, String)> =
        it_files().into_iter().filter(|(f, _)| f != "tests/it/layers.rs").collect();
    assert!(files.len() > 10, "the it binary's files were found: {}", files.len());
    let problems = habit_problems(&files);
    assert!(problems.is_empty(), "test habits broken (docs/testing.md):\n{}", problems.join("\n"));
}

#[test]
fn the_habit_checker_sees_a_fixed_budget_a_private_slack_a_hand_printed_skip_and_a_short_status_list() {
    let file = |name: &str, text: &str| (format!("tests/it/{name}"), text.to_string());
    let (slack_var, skip_line) = (["HSSV_TEST", "_SLACK"].concat(), ["SKIP", "PED"].concat());
    let good = vec![
        file("a.rs", "let limit = crate::support::budget(Duration::from_secs(1));\nassert!(took < limit);\n"),
        file("b.rs", "while sent.elapsed() < Duration::from_millis(1500) {\n    poll();\n}\n"),
        file("c.rs", "// assert!(took < Duration::from_secs(1)) in a comment\nlet ok = is_final(&v);\n"),
        file("e.rs", "assert!(matches!(b[\"status\"].as_str(), Some(\"cancelled\" | \"aborted\")));\n"),
        file("support/mod.rs", &format!("std::env::var(\"{slack_var}\");\neprintln!(\"{skip_line}: x\");\n")),
    ];
    assert_eq!(habit_problems(&good), Vec::<String>::new());
    let bad = vec![
        file("a.rs", "assert!(\n    took < Duration::from_secs(1),\n    \"slow\"\n);\n"),
        file("b.rs", &format!("let f = std::env::var(\"{slack_var}\");\n")),
        file("c.rs", &format!("eprintln!(\"{skip_line}: needs python3\");\n")),
        file("d.rs", "matches!(v[\"status\"].as_str(), Some(\"done\" | \"cancelled\" | \"interrupted\"))\n"),
    ];
    let problems = habit_problems(&bad);
    assert_eq!(problems.len(), 4, "{problems:#?}");
    for (p, says) in problems.iter().zip([
        "tests/it/a.rs:2: a time bound",
        "tests/it/b.rs:1: reads HSSV_TEST_SLACK",
        "tests/it/c.rs:1: prints a skip",
        "tests/it/d.rs:1: a list of final statuses",
    ]) {
        assert!(p.starts_with(says), "{p} should say {says}");
    }
}

/// The top-level arguments of the generic list that starts at `s` (just after its `<`).
fn generic_args(s: &str) -> Vec<String> {
    let (mut depth, mut args, mut cur) = (0usize, Vec::new(), String::new());
    for c in s.chars() {
        match c {
            '<' | '(' | '[' => depth += 1,
            '>' | ')' | ']' if depth == 0 => break,
            '>' | ')' | ']' => depth -= 1,
            ',' if depth == 0 => {
                args.push(std::mem::take(&mut cur).trim().to_string());
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    args.push(cur.trim().to_string());
    args
}

/// `code` without its `#[cfg(test)] mod … { … }` blocks (braces matched).
fn without_test_modules(code: &str) -> String {
    let mut out = String::with_capacity(code.len());
    let mut rest = code;
    while let Some(at) = rest.find("#[cfg(test)]\nmod ") {
        out.push_str(&rest[..at]);
        let after = &rest[at..];
        let Some(open) = after.find(['{', ';']) else { return out };
        if after.as_bytes()[open] == b';' {
            rest = &after[open + 1..];
            continue;
        }
        let mut depth = 0usize;
        let end = after[open..].char_indices().find_map(|(i, c)| {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                _ => {}
            }
            (depth == 0).then_some(open + i + 1)
        });
        rest = &after[end.unwrap_or(after.len())..];
    }
    out.push_str(rest);
    out
}

/// Where the errors break their layering (ARCHITECTURE.md, `runner/model`'s `error.rs`), one
/// line each: a library crate's `pub fn` whose result's error is a bare `String` (a crate's
/// callers get typed errors), and a variant of `model::Error` naming a crate above it or
/// boxing any error at all. The binary's functions are its own; test modules are skipped.
fn error_problems(packages: &[(String, PathBuf)]) -> Vec<String> {
    let mut problems = Vec::new();
    let names: Vec<&str> = packages.iter().map(|(n, _)| n.as_str()).filter(|n| *n != "model").collect();
    for (name, dir) in packages.iter().filter(|(n, _)| n != "hssv") {
        let files = source_files(dir);
        let code_of_module = |segs: &[&str]| -> Option<&str> {
            let candidates = match segs {
                [] => vec!["lib.rs".to_string()],
                _ => vec![format!("{}.rs", segs.join("/")), format!("{}/mod.rs", segs.join("/"))],
            };
            files.iter().find(|(f, _)| candidates.contains(f)).map(|(_, c)| c.as_str())
        };
        // A file's functions are the crate's API only when every module on its path is `pub mod`.
        let public = |file: &str| {
            let path = file.trim_end_matches(".rs").trim_end_matches("/mod").trim_end_matches("lib");
            let segs: Vec<&str> = path.split('/').filter(|s| !s.is_empty()).collect();
            (0..segs.len()).all(|i| {
                code_of_module(&segs[..i])
                    .is_some_and(|parent| parent.contains(&format!("pub mod {};", segs[i])))
            })
        };
        for (file, code) in &files {
            if file.starts_with("tests") || file.contains("/tests") || !public(file) {
                continue;
            }
            let code = without_test_modules(code);
            let code = code.as_str();
            for (at, _) in code.match_indices("pub ") {
                let rest = &code[at + 4..];
                let rest = rest.strip_prefix("async ").unwrap_or(rest);
                let Some(sig) = rest.strip_prefix("fn ") else { continue };
                let sig = &sig[..sig.find(['{', ';']).unwrap_or(sig.len())];
                // The result type follows the parameters' closing parenthesis (a parameter may
                // be a closure with a `->` of its own).
                let Some(open) = sig.find('(') else { continue };
                let mut depth = 0usize;
                let close = sig[open..].char_indices().find_map(|(i, c)| {
                    match c {
                        '(' => depth += 1,
                        ')' => depth -= 1,
                        _ => {}
                    }
                    (depth == 0).then_some(open + i)
                });
                let Some(close) = close else { continue };
                let (head, ret) = (&sig[..open], &sig[close..]);
                let Some((_, ret)) = ret.split_once("->") else { continue };
                let untyped = ret.match_indices("Result<").any(|(i, _)| {
                    let args = generic_args(&ret[i + "Result<".len()..]);
                    args.len() == 2 && args[1] == "String"
                });
                if untyped {
                    let f = head.split('<').next().unwrap_or(head).trim();
                    problems.push(format!("{name}/src/{file}: pub fn {f} returns a `String` error"));
                }
            }
        }
        if name == "model" {
            let text = std::fs::read_to_string(dir.join("src/error.rs")).unwrap_or_default();
            let code = code_of(&text);
            let Some(start) = code.find("pub enum Error {") else {
                problems.push("model/src/error.rs has no `pub enum Error`".into());
                continue;
            };
            let body = &code[start..];
            let body = &body[..body.find("\n}").unwrap_or(body.len())];
            for line in body.lines().skip(1) {
                let word: String =
                    line.trim().chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                let variant =
                    !line.starts_with("        ") && word.starts_with(|c: char| c.is_ascii_uppercase());
                if variant && names.iter().any(|n| word.eq_ignore_ascii_case(n)) {
                    problems.push(format!("model::Error::{word} names the crate above it"));
                }
                if let Some(n) = names.iter().find(|n| mentions(line, &format!("{n}::"))) {
                    problems.push(format!(
                        "model::Error holds a type of `{n}`, a crate above it: {}",
                        line.trim()
                    ));
                }
                if line.contains("dyn ") {
                    problems
                        .push(format!("model::Error boxes any error, an upper crate's too: {}", line.trim()));
                }
            }
        }
    }
    problems
}

#[test]
fn errors_are_typed_across_crates_and_the_model_names_no_crate_above_it() {
    let problems = error_problems(&packages());
    assert!(problems.is_empty(), "errors out of their layers:\n{}", problems.join("\n"));
}

#[test]
fn the_error_checker_sees_a_string_error_an_upper_variant_and_a_boxed_one() {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("errors-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let krate = |name: &str, files: &[(&str, &str)]| {
        let d = dir.join(name);
        std::fs::create_dir_all(d.join("src")).unwrap();
        std::fs::write(d.join("Cargo.toml"), format!("[package]\nname = \"{name}\"\n")).unwrap();
        for (f, text) in files {
            std::fs::write(d.join("src").join(f), text).unwrap();
        }
        (name.to_string(), d)
    };
    let model = |variants: &str| format!("pub enum Error {{\n    Config(String),\n{variants}}}\n");
    let clean = vec![
        krate("model", &[("error.rs", &model("    Io {\n        path: String,\n    },\n"))]),
        krate(
            "scenario",
            &[
                (
                    "lib.rs",
                    "mod inner;\npub mod open;\npub fn a() -> Result<BTreeMap<String, String>, Error> {}\n\
                     pub(crate) fn b() -> Result<(), String> {}\n\
                     // pub fn c() -> Result<(), String> in a comment\n\
                     #[cfg(test)]\nmod tests {\n    pub fn d() -> Result<(), String> { if x { y } }\n}\n",
                ),
                ("tests.rs", "pub fn e() -> Result<(), String> {}\n"),
                ("inner.rs", "pub fn g() -> Result<(), String> {}\n"),
                ("open.rs", "pub fn h(f: impl Fn(u8) -> Result<u8, String>) -> Vec<u8> {}\n"),
            ],
        ),
        krate("hssv", &[("main.rs", "pub fn f() -> Result<String, String> {}\n")]),
    ];
    assert_eq!(error_problems(&clean), Vec::<String>::new());

    let _ = std::fs::remove_dir_all(&dir);
    let broken = vec![
        krate(
            "model",
            &[(
                "error.rs",
                &model(
                    "    Scenario { line: usize },\n    Wrapped(scenario::Error),\n    Layer(Box<dyn std::error::Error>),\n",
                ),
            )],
        ),
        krate("scenario", &[]),
        krate(
            "rig",
            &[
                (
                    "lib.rs",
                    "pub mod gate;\npub fn serve(a: u16) -> Result<Server, String> {}\n\
                     impl X {\n    pub async fn feasible(&self) -> Result<std::result::Result<(), String>> {}\n}\n",
                ),
                (
                    "gate.rs",
                    "#[cfg(test)]\nmod tests {\n    fn t() {}\n}\npub fn check(p: &Plan) -> Result<(), String> {}\n",
                ),
            ],
        ),
    ];
    let problems = error_problems(&broken);
    let has = |s: &str| problems.iter().any(|p| p.contains(s));
    assert!(has("model::Error::Scenario names the crate above it"), "{problems:#?}");
    assert!(has("holds a type of `scenario`"), "{problems:#?}");
    assert!(has("boxes any error"), "{problems:#?}");
    assert!(has("rig/src/lib.rs: pub fn serve returns a `String` error"), "{problems:#?}");
    assert!(has("rig/src/lib.rs: pub fn feasible returns a `String` error"), "{problems:#?}");
    assert!(has("rig/src/gate.rs: pub fn check returns a `String` error"), "{problems:#?}");
    assert_eq!(problems.len(), 6, "{problems:#?}");
    let _ = std::fs::remove_dir_all(&dir);
}
