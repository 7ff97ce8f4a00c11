//! End-to-end: `hssv regress` on a small suite in a temp folder — a baseline written by
//! --update-baseline passes, a degraded controller fails naming the metrics that moved,
//! the JUnit file parses as JUnit, and the HTML report renders in a headless browser.

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn text(o: &Output) -> String {
    format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hssv-regress-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

const STEP: &str = r#"describe("one 5° step and back");
settle(1.0);
segment("step");
pitch_to(deg(5.0));  hold(3.0);
pitch_to(deg(0.0));  hold(2.0);
expect("overshoot_pct_max", "<", 200.0);
"#;

const SWEEP: &str = r#"describe("a 3° step with the fin lift ±10%");
sweep("vehicle.fin_cl_alpha", [2.7, 3.3]);
settle(1.0);
pitch_to(deg(3.0));  hold(3.0);
"#;

const GUST: &str = r#"describe("a 1° gust at 1 Hz for 3 s, then calm");
settle(1.0);
gust_on(1.0, deg(1.0));  hold(3.0);  gust_off();  hold(1.0);
expect("gust_pitch_rms_deg", "<", 3.0);
"#;

/// The engineer's part of the baseline: a robustness entry on `step`.
const CONFIG: &str = r#"{
  "format": "hssv-regression-baseline", "version": 1,
  "scenarios": { "step": { "robust": { "seeds": 4, "perturb": { "vehicle.fin_cl_alpha": "uniform_rel(0.1)" }, "judge": "worst" } } }
}"#;

/// A small suite (three scenarios, four runs, plus four robust runs) with a fresh baseline.
fn suite(tag: &str) -> PathBuf {
    let d = temp_dir(tag);
    for (name, src) in [("step.rhai", STEP), ("sweep.rhai", SWEEP), ("gust.rhai", GUST)] {
        std::fs::write(d.join(name), src).unwrap();
    }
    std::fs::write(d.join("baseline.json"), CONFIG).unwrap();
    let out = hssv(&["regress", d.to_str().unwrap(), "--update-baseline"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    d
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn an_updated_baseline_passes_and_a_degraded_controller_fails_naming_the_metrics() {
    let d = suite("degrade");
    let baseline: Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("baseline.json")).unwrap()).unwrap();
    let step = &baseline["scenarios"]["step"];
    assert_eq!(step["robust"]["seeds"], 4, "the robustness entry survives the update");
    let p0 = &step["points"]["0"];
    let overshoot = p0["metrics"]["overshoot_pct_max"]["value"].as_f64().unwrap();
    assert!(p0["metrics"]["overshoot_pct_max"]["abs"].is_number());
    assert!(p0["theta"]["theta_deg"].as_array().unwrap().len() > 100, "θ at 20 Hz over 6 s");
    assert!(p0["robust"]["overshoot_pct_max"]["p95"].is_number());
    assert_eq!(baseline["scenarios"]["sweep"]["points"]["1"]["params"]["vehicle.fin_cl_alpha"], 3.3);

    // Unchanged: everything passes, and the reports say so.
    let (junit, html) = (d.join("junit.xml"), d.join("report.html"));
    let out = hssv(&["regress", s(&d), "--junit", s(&junit), "--report", s(&html)]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    let doc = xml::parse(&std::fs::read_to_string(&junit).unwrap()).unwrap();
    let cases = check_junit(&doc);
    validate_junit(&junit);
    assert_eq!(cases.len(), 5, "step, step robust, sweep[0], sweep[1], gust");
    assert!(cases.iter().all(|c| c.1.is_empty()), "{cases:?}");

    // Outer gain ×3 (2.0 → 6.0): the suite fails and names what moved, with numbers.
    let degraded = STEP.replace("settle(1.0);", "set(\"controller.outer_kp\", 6.0);\nsettle(1.0);");
    std::fs::write(d.join("step.rhai"), degraded).unwrap();
    let out = hssv(&["regress", s(&d), "--junit", s(&junit), "--report", s(&html)]);
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    let want = format!("overshoot_pct_max moved: baseline {overshoot:.4}");
    let want = want.trim_end_matches('0').trim_end_matches('.');
    assert!(t.contains(want), "names the metric and its baseline ({want}):\n{t}");
    assert!(t.contains("tolerance ±max(3, 15%)"), "{t}");
    assert!(t.contains("cav_rate_max_deg_s moved"), "{t}");
    assert!(t.contains("θ trace left the band"), "{t}");
    assert!(t.contains("overshoot_pct_max worst over 4 robust runs moved"), "{t}");
    assert!(t.lines().any(|l| l.starts_with("PASS  gust")), "the other scenarios still pass:\n{t}");
    let doc = xml::parse(&std::fs::read_to_string(&junit).unwrap()).unwrap();
    let cases = check_junit(&doc);
    validate_junit(&junit);
    let step = cases.iter().find(|c| c.0 == "step").expect("a step test case");
    assert!(
        step.1.iter().any(|m| m.starts_with("overshoot_pct_max moved") && m.contains("measured")),
        "{step:?}"
    );
    assert!(cases.iter().find(|c| c.0 == "gust").unwrap().1.is_empty());
    let page = std::fs::read_to_string(&html).unwrap();
    assert!(page.contains("<h2>Regressions</h2>") && page.contains("overshoot_pct_max"));
    // Provenance: date, version and commit on the page.
    let version = format!("by hssv {}", env!("CARGO_PKG_VERSION"));
    assert!(
        page.contains(&version) && page.contains("(commit <code>") && page.contains(" UTC on "),
        "{page}"
    );
    render_in_browser(&html);
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_metric_the_run_no_longer_measures_fails_by_name() {
    let d = suite("missing");
    let path = d.join("baseline.json");
    let mut b: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    b["scenarios"]["step"]["points"]["0"]["metrics"]["gust_pitch_rms_deg"] =
        serde_json::json!({"value": 0.9, "abs": 0.05, "rel": 0.1});
    std::fs::write(&path, serde_json::to_string(&b).unwrap()).unwrap();
    let out = hssv(&["regress", s(&d)]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(
        text(&out).contains("gust_pitch_rms_deg is in the baseline (0.9 deg) but the run did not measure it"),
        "{}",
        text(&out)
    );
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn a_scenario_without_a_baseline_fails_and_an_update_adds_it() {
    let d = suite("new");
    std::fs::write(d.join("extra.rhai"), STEP).unwrap();
    let out = hssv(&["regress", s(&d)]);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out));
    assert!(text(&out).contains("no baseline for scenario 'extra'"), "{}", text(&out));
    let out = hssv(&["regress", s(&d), "--update-baseline"]);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out));
    assert_eq!(hssv(&["regress", s(&d)]).status.code(), Some(0));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let d = temp_dir("bad");
    let case = |args: &[&str], want: &str| {
        let out = hssv(args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", text(&out));
        assert!(text(&out).contains(want), "{args:?}: want '{want}' in:\n{}", text(&out));
    };
    case(&["regress", s(&d.join("nowhere"))], "not a folder of scenarios");
    case(&["regress", s(&d)], "holds no .rhai scenarios");
    std::fs::write(d.join("step.rhai"), STEP).unwrap();
    case(&["regress", s(&d)], "--update-baseline");
    std::fs::write(d.join("baseline.json"), "{ \"format\": \"hssv-regression-baseline\", ").unwrap();
    case(&["regress", s(&d)], "not a valid baseline");
    std::fs::write(d.join("baseline.json"), r#"{"format": "hssv-regression-baseline", "version": 7}"#)
        .unwrap();
    case(&["regress", s(&d)], "version 7 is not supported");
    case(&["regress", s(&d), "--server", "ftp://127.0.0.1:9"], "must start with http://");
    std::fs::write(d.join("baseline.json"), r#"{"format": "hssv-regression-baseline", "version": 1}"#)
        .unwrap();
    // An unreachable server is the environment's fault: exit 3, not 2.
    let out = hssv(&["regress", s(&d), "--server", "http://127.0.0.1:9"]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out));
    assert!(text(&out).contains("cannot reach the server"), "{}", text(&out));
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn the_committed_default_baseline_covers_the_default_suite() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/regression");
    let b = regress::Baseline::load(&dir.join("baseline.json")).expect("the default baseline loads");
    for e in std::fs::read_dir(&dir).unwrap().flatten() {
        let p = e.path();
        if p.extension().is_some_and(|x| x == "rhai") {
            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
            let sb = b.scenarios.get(&name).unwrap_or_else(|| panic!("no baseline for {name}"));
            assert!(sb.points.values().all(|pt| pt.theta.is_some() && !pt.metrics.is_empty()), "{name}");
        }
    }
    let steps = b.scenarios["steps"].robust.as_ref().expect("a robustness entry on steps");
    assert_eq!(steps.seeds, 8);
    assert!(steps.perturb.contains_key("vehicle.fin_cl_alpha"));
}

/// Each test case of a JUnit document: its name and its failure messages; checks the
/// counts and the attributes JUnit readers need.
fn check_junit(doc: &xml::Element) -> Vec<(String, Vec<String>)> {
    assert_eq!(doc.name, "testsuites");
    let suites: Vec<&xml::Element> = doc.children.iter().filter(|e| e.name == "testsuite").collect();
    assert_eq!(suites.len(), 1);
    let suite = suites[0];
    for a in ["name", "tests", "failures", "errors", "time"] {
        assert!(suite.attr(a).is_some(), "testsuite has no {a}");
    }
    let cases: Vec<&xml::Element> = suite.children.iter().filter(|e| e.name == "testcase").collect();
    assert_eq!(suite.attr("tests").unwrap().parse::<usize>().unwrap(), cases.len());
    let failing = cases.iter().filter(|c| c.children.iter().any(|e| e.name == "failure")).count();
    assert_eq!(suite.attr("failures").unwrap().parse::<usize>().unwrap(), failing);
    assert_eq!(suite.attr("errors"), Some("0"));
    assert!(suite.attr("time").unwrap().parse::<f64>().is_ok());
    // Provenance: when (UTC, whole seconds), where, and which build against which baseline.
    let ts = suite.attr("timestamp").expect("a timestamp");
    assert!(ts.len() == 19 && ts.as_bytes()[10] == b'T', "{ts}");
    assert!(suite.attr("hostname").is_some_and(|h| !h.is_empty()));
    let props = suite.children.iter().find(|e| e.name == "properties").expect("<properties>");
    let prop = |n: &str| {
        props
            .children
            .iter()
            .find(|p| p.attr("name") == Some(n))
            .and_then(|p| p.attr("value"))
            .map(str::to_string)
    };
    assert_eq!(prop("hssv.version").as_deref(), Some(env!("CARGO_PKG_VERSION")));
    assert!(
        prop("hssv.commit").is_some_and(|c| c == "unknown" || c.len() >= 40),
        "{:?}",
        prop("hssv.commit")
    );
    assert!(prop("baseline.hash").is_some_and(|h| h.starts_with("sha256:")), "{:?}", prop("baseline.hash"));
    assert!(prop("suite").is_some());
    cases
        .iter()
        .map(|c| {
            assert!(c.attr("classname").is_some_and(|n| n.contains('.')), "classname suite.scenario");
            assert!(c.attr("time").unwrap().parse::<f64>().is_ok());
            let msgs = c
                .children
                .iter()
                .filter(|e| e.name == "failure")
                .map(|f| f.attr("message").expect("a failure has a message").to_string())
                .collect();
            (c.attr("name").unwrap().to_string(), msgs)
        })
        .collect()
}

/// Validates a JUnit file against Jenkins' junit-10.xsd (vendored in tests/fixtures) with
/// Debian's xmllint; a missing xmllint skips outside CI and fails in CI.
fn validate_junit(path: &Path) {
    let xsd = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/junit-10.xsd");
    let out = match Command::new("xmllint").args(["--noout", "--schema", xsd]).arg(path).output() {
        Ok(o) => o,
        Err(e) => {
            crate::support::tool_missing(
                "regress_cli JUnit schema",
                &format!("xmllint is missing ({e}; Debian's libxml2-utils)"),
            );
            return;
        }
    };
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && err.contains("validates"), "junit-10.xsd: {err}");
}

/// Runs a command with its output in files (a pipe would fill up and stall it), killing
/// it after `limit`; returns its standard output.
fn run_with_limit(mut cmd: Command, limit: Duration, dir: &Path) -> String {
    let (out, err) = (dir.join("chromium.out"), dir.join("chromium.err"));
    let file = |p: &Path| Stdio::from(std::fs::File::create(p).expect("a log file"));
    let mut child =
        cmd.stdin(Stdio::null()).stdout(file(&out)).stderr(file(&err)).spawn().expect("chromium starts");
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("chromium runs") {
            break status;
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "chromium took more than {limit:?}: {}",
                std::fs::read_to_string(&err).unwrap_or_default()
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let stdout = std::fs::read_to_string(&out).unwrap_or_default();
    assert!(status.success(), "chromium: {status}: {}", std::fs::read_to_string(&err).unwrap_or_default());
    stdout
}

/// Renders the report in headless Chromium: a screenshot with content, and the SVG plots in
/// the rendered DOM. Without Chromium it fails in CI and is skipped (with a message) locally.
fn render_in_browser(html: &Path) {
    let page = std::fs::read_to_string(html).unwrap();
    for banned in ["<script", "http://", "https://", "@import", "url(", "<link", "@font-face"] {
        assert!(!page.contains(banned), "the report must be self-contained, found {banned}");
    }
    let Some(chromium) =
        ["/usr/bin/chromium", "/usr/bin/chromium-browser"].iter().find(|p| Path::new(p).exists())
    else {
        crate::support::tool_missing("regress_cli report in a browser", "/usr/bin/chromium is not installed");
        return;
    };
    let dir = html.parent().unwrap();
    let (png, profile) = (dir.join("report.png"), dir.join("chromium-profile"));
    let url = format!("file://{}", html.canonicalize().unwrap().display());
    let base = |extra: &[&str]| {
        let mut c = Command::new(chromium);
        c.args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run"])
            .arg(format!("--user-data-dir={}", profile.display()))
            .args(extra)
            .arg(&url);
        c
    };
    let shot = format!("--screenshot={}", png.display());
    run_with_limit(base(&[&shot, "--window-size=1200,2400"]), Duration::from_secs(120), dir);
    let bytes = std::fs::read(&png).expect("chromium wrote the screenshot");
    assert!(bytes.starts_with(b"\x89PNG"), "a PNG");
    assert!(bytes.len() > 50_000, "a page with tables and plots, not a blank one: {} bytes", bytes.len());
    let dom = run_with_limit(base(&["--dump-dom"]), Duration::from_secs(120), dir);
    assert!(dom.matches("<svg").count() >= 4, "one plot per run in the rendered page");
    assert!(dom.contains("<polyline") && dom.contains("tolerance band") && dom.contains("time t (s)"));
}

/// Just enough of XML to check a JUnit file: elements, attributes, text, the five
/// entities and character references; anything malformed is an error.
mod xml {
    #[derive(Debug)]
    pub struct Element {
        pub name: String,
        pub attrs: Vec<(String, String)>,
        pub children: Vec<Element>,
    }

    impl Element {
        pub fn attr(&self, k: &str) -> Option<&str> {
            self.attrs.iter().find(|(n, _)| n == k).map(|(_, v)| v.as_str())
        }
    }

    fn unescape(s: &str) -> Result<String, String> {
        let mut out = String::new();
        let mut rest = s;
        while let Some(i) = rest.find('&') {
            out.push_str(&rest[..i]);
            let j = rest[i..].find(';').ok_or("unterminated entity")? + i;
            let ent = &rest[i + 1..j];
            let ch = match ent {
                "amp" => '&',
                "lt" => '<',
                "gt" => '>',
                "quot" => '"',
                "apos" => '\'',
                _ if ent.starts_with('#') => {
                    let n = ent[1..].parse::<u32>().map_err(|_| format!("bad reference &{ent};"))?;
                    char::from_u32(n).ok_or("bad character")?
                }
                _ => return Err(format!("unknown entity &{ent};")),
            };
            out.push(ch);
            rest = &rest[j + 1..];
        }
        out.push_str(rest);
        if out.contains('<') && !s.contains("&lt;") {
            return Err("a raw < in text".into());
        }
        Ok(out)
    }

    struct P<'a> {
        s: &'a str,
        i: usize,
    }

    impl P<'_> {
        fn rest(&self) -> &str {
            &self.s[self.i..]
        }
        fn ws(&mut self) {
            while self.rest().starts_with(char::is_whitespace) {
                self.i += self.rest().chars().next().map_or(1, char::len_utf8);
            }
        }
        fn name(&mut self) -> Result<String, String> {
            let n: String =
                self.rest().chars().take_while(|c| c.is_alphanumeric() || "-_:.".contains(*c)).collect();
            if n.is_empty() {
                return Err(format!("a name expected at {}", self.i));
            }
            self.i += n.len();
            Ok(n)
        }
        fn element(&mut self) -> Result<Element, String> {
            if !self.rest().starts_with('<') {
                return Err(format!("< expected at {}", self.i));
            }
            self.i += 1;
            let name = self.name()?;
            let mut attrs = Vec::new();
            loop {
                self.ws();
                if self.rest().starts_with("/>") {
                    self.i += 2;
                    return Ok(Element { name, attrs, children: Vec::new() });
                }
                if self.rest().starts_with('>') {
                    self.i += 1;
                    break;
                }
                let k = self.name()?;
                self.ws();
                if !self.rest().starts_with("=\"") {
                    return Err(format!("attribute {k} without a quoted value"));
                }
                self.i += 2;
                let end = self.rest().find('"').ok_or("unterminated attribute")?;
                let v = &self.s[self.i..self.i + end];
                if v.contains('<') {
                    return Err(format!("a raw < in attribute {k}"));
                }
                attrs.push((k, unescape(v)?));
                self.i += end + 1;
            }
            let mut children = Vec::new();
            loop {
                let text_end = self.rest().find('<').ok_or(format!("</{name}> missing"))?;
                unescape(&self.s[self.i..self.i + text_end])?;
                self.i += text_end;
                if self.rest().starts_with("</") {
                    self.i += 2;
                    let close = self.name()?;
                    if close != name {
                        return Err(format!("</{close}> closes <{name}>"));
                    }
                    self.ws();
                    if !self.rest().starts_with('>') {
                        return Err("> expected".into());
                    }
                    self.i += 1;
                    return Ok(Element { name, attrs, children });
                }
                children.push(self.element()?);
            }
        }
    }

    /// Parses a document with an optional XML declaration and one root element.
    pub fn parse(s: &str) -> Result<Element, String> {
        let mut p = P { s, i: 0 };
        if p.rest().starts_with("<?xml") {
            p.i += p.rest().find("?>").ok_or("unterminated declaration")? + 2;
        }
        p.ws();
        let root = p.element()?;
        p.ws();
        if !p.rest().is_empty() {
            return Err("content after the root element".into());
        }
        Ok(root)
    }
}
