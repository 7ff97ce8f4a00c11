//! The command line as a lab's shell and scripts meet it: completions for bash, zsh and fish
//! and man pages that name every subcommand and option the parser accepts, and `--json`
//! errors as the API's problem on stdout with the exit code of the error.

use serde_json::Value;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn fresh(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hssv-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Every subcommand path (`["token", "create"]`) and its long options, read from `--help`
/// of each level (the parser's own listing, not the generators').
fn tree() -> Vec<(Vec<String>, BTreeSet<String>)> {
    let mut out = Vec::new();
    let mut todo = vec![Vec::<String>::new()];
    while let Some(path) = todo.pop() {
        let mut args: Vec<&str> = path.iter().map(String::as_str).collect();
        args.push("--help");
        let help = text(&hssv(&args));
        let mut options = BTreeSet::new();
        let mut in_commands = false;
        for line in help.lines() {
            if line.starts_with("Commands:") {
                in_commands = true;
                continue;
            }
            if !line.starts_with(' ') {
                in_commands = false;
            }
            let word = line.split_whitespace().next().unwrap_or("");
            if in_commands && !word.is_empty() && word != "help" {
                let mut sub = path.clone();
                sub.push(word.to_string());
                todo.push(sub);
            }
            // An option's own line: `  -s, --long <V>  help` or `      --long  help`.
            let trimmed = line.trim_start();
            let own = trimmed.strip_prefix("--").or_else(|| {
                let short = trimmed.strip_prefix('-')?.split_once(", --")?;
                (short.0.len() == 1).then_some(short.1)
            });
            if let Some(long) = own.and_then(|o| o.split_whitespace().next()) {
                options.insert(long.split(['=', '<']).next().unwrap_or(long).to_string());
            }
        }
        assert!(path.len() < 4, "the tree is shallow: {path:?}");
        out.push((path, options));
    }
    out
}

#[test]
fn completions_for_bash_zsh_and_fish_name_every_subcommand_and_option() {
    let tree = tree();
    assert!(tree.len() > 25, "the walk sees the whole tree: {}", tree.len());
    assert!(tree.iter().any(|(p, o)| p == &["runs", "list"] && o.contains("status")), "{tree:?}");
    for shell in ["bash", "zsh", "fish"] {
        let out = hssv(&["completions", shell]);
        assert!(out.status.success(), "{shell}: {}", String::from_utf8_lossy(&out.stderr));
        let script = text(&out);
        for (path, options) in &tree {
            if let Some(last) = path.last() {
                assert!(script.contains(last.as_str()), "{shell}: no subcommand {path:?}");
            }
            for o in options {
                assert!(
                    script.contains(&format!("--{o}")) || script.contains(&format!("-l {o}")),
                    "{shell}: no --{o} of {path:?}"
                );
            }
        }
    }
    // The scripts are what the shells accept: bash parses its own (fish and zsh may be absent).
    let dir = fresh("completions");
    let file = dir.join("hssv.bash");
    std::fs::write(&file, text(&hssv(&["completions", "bash"]))).unwrap();
    let parsed = Command::new("bash").arg("-n").arg(&file).output().unwrap();
    assert!(parsed.status.success(), "bash -n: {}", String::from_utf8_lossy(&parsed.stderr));
    let bad = hssv(&["completions", "tcsh"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("bash, zsh, fish"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn man_pages_cover_every_subcommand_and_option() {
    let dir = fresh("man");
    let out = hssv(&["man", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for (path, options) in tree() {
        let name =
            std::iter::once("hssv".to_string()).chain(path.iter().cloned()).collect::<Vec<_>>().join("-");
        let page = std::fs::read_to_string(dir.join(format!("{name}.1")))
            .unwrap_or_else(|e| panic!("{name}.1: {e}"));
        assert!(page.starts_with(".ie") || page.contains(".TH"), "{name}.1 is roff");
        for o in &options {
            // roff escapes the dashes: \-\-status.
            assert!(page.contains(&format!("\\-\\-{}", o.replace('-', "\\-"))), "{name}.1: no --{o}");
        }
    }
    // man(1) itself reads the page, where it is installed.
    if Path::new("/usr/bin/man").exists() {
        let shown =
            Command::new("man").arg(dir.join("hssv-runs-list.1")).env("MANPAGER", "cat").output().unwrap();
        let shown = String::from_utf8_lossy(&shown.stdout).replace('\u{2010}', "-");
        assert!(shown.contains("--status"), "{shown}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

fn problem(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("{e}: stdout {} stderr {}", text(o), String::from_utf8_lossy(&o.stderr)))
}

#[test]
fn check_and_run_json_print_errors_as_the_apis_problem_with_line_and_column() {
    let dir = fresh("json-errors");
    let syntax = dir.join("syntax.rhai");
    std::fs::write(&syntax, "settle(1.0);\npitch_to(deg(5.0)\nhold(1.0);\n").unwrap();
    let range = dir.join("range.rhai");
    std::fs::write(&range, "settle(1.0);\npitch_to(deg(80.0));\nhold(1.0);\n").unwrap();
    for command in ["check", "run"] {
        for (file, line) in [(&syntax, 3), (&range, 2)] {
            let plain = hssv(&[command, file.to_str().unwrap()]);
            let json = hssv(&[command, file.to_str().unwrap(), "--json"]);
            assert_eq!(json.status.code(), plain.status.code(), "{command} {file:?}: the same exit code");
            assert_eq!(json.status.code(), Some(2));
            let p = problem(&json);
            assert_eq!(p["code"], "invalid_script", "{p}");
            assert!(p["message"].as_str().unwrap().contains(file.to_str().unwrap()), "{p}");
            let e = &p["errors"][0];
            assert_eq!(e["line"], line, "{command} {file:?}: {p}");
            assert!(e["column"].as_u64().is_some_and(|c| c >= 1), "{p}");
            // The same shape a client of the API reads.
            let typed: api::problem::Problem = serde_json::from_value(p.clone()).unwrap();
            assert!(!typed.errors.is_empty());
        }
    }
    let missing = hssv(&["check", "/nonexistent/x.rhai", "--json"]);
    assert_eq!(missing.status.code(), Some(2));
    let p = problem(&missing);
    assert_eq!(p["code"], "invalid_request", "{p}");
    assert!(p["message"].as_str().unwrap().contains("/nonexistent/x.rhai"), "{p}");
    let _ = std::fs::remove_dir_all(&dir);
}
