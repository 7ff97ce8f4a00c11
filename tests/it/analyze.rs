//! End-to-end: `hssv analyze` as a user runs it (docs/model.md §4–§5).

use serde_json::Value;
use std::process::{Command, Output};

fn hssv(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hssv")).args(args).output().expect("the hssv binary runs")
}

fn json_of(args: &[&str]) -> Value {
    let out = hssv(args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("--json prints one JSON object")
}

fn matrix(v: &Value) -> Vec<Vec<f64>> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect()
}

fn assert_rel(got: f64, want: f64, rel: f64, what: &str) {
    let tol = rel * want.abs().max(1e-9);
    assert!((got - want).abs() <= tol, "{what}: got {got}, want {want}");
}

#[test]
fn reproduces_the_spec_linear_model() {
    let v = json_of(&["analyze", "--vehicle", "tunnel-scale-2015", "--json"]);
    let a = matrix(&v["linear"]["A"]);
    let want_a = [
        [-2.488003, 0.0, 0.0, -9.81],
        [0.0, -2.304750, 4.207233, 0.0],
        [0.0, -47.471864, -3.764519, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];
    let b = matrix(&v["linear"]["B"]);
    let want_b = [[0.0, 0.0], [5.461167, -10.117853], [-127.663642, -208.401481], [0.0, 0.0]];
    for i in 0..4 {
        for j in 0..4 {
            assert_rel(a[i][j], want_a[i][j], 1e-5, &format!("A[{i}][{j}]"));
        }
        for j in 0..2 {
            assert_rel(b[i][j], want_b[i][j], 1e-5, &format!("B[{i}][{j}]"));
        }
    }
    let ev = matrix(&v["linear"]["eigenvalues"]);
    let mut want = vec![[-2.488003, 0.0], [0.0, 0.0], [-3.034634, 14.113556], [-3.034634, -14.113556]];
    for e in &ev {
        let k = want
            .iter()
            .position(|w| {
                (w[0] - e[0]).abs() <= 1e-5 * w[0].abs().max(1.0)
                    && (w[1] - e[1]).abs() <= 1e-5 * w[1].abs().max(1.0)
            })
            .unwrap_or_else(|| panic!("unexpected eigenvalue {e:?}"));
        want.remove(k);
    }
    assert!(want.is_empty(), "missing eigenvalues {want:?}");
    assert_eq!(v["trim"]["mode"], "supported");
    assert_rel(v["trim"]["eq"]["z_n"].as_f64().unwrap(), -2.0 * 9.81, 1e-12, "Z_eq carries the weight");
}

#[test]
fn free_trim_of_the_tunnel_vehicle_exits_2_naming_the_needed_deflections() {
    let out = hssv(&["analyze", "--vehicle", "tunnel-scale-2015", "--trim", "free"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("trim infeasible") && err.contains("δc0 ≈") && err.contains("δf0 ≈"), "{err}");
    assert!(out.stdout.is_empty(), "nothing half-printed on stdout");
}

#[test]
fn a_vehicle_file_at_another_point_linearises_correctly() {
    // Closed forms of the §3 derivatives at δ0 = 0: dynamic pressure q̄ = ½ρV², fin lift slope
    // per unit plunge velocity k = q̄ A_f C_Lα / V, and gravity rotated by θ0.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/fast-pitched.toml");
    let v = json_of(&["analyze", "--vehicle", path, "--json"]);
    let a = matrix(&v["linear"]["A"]);
    let (rho, m, iyy, g, v0, th) = (1000.0, 2.0, 0.0077, 9.81, 6.2f64, 6f64.to_radians());
    let area_c = std::f64::consts::PI * 0.02 * 0.02;
    let (area_f, cl, xf) = (0.035 * 0.020, 3.8, 0.0793);
    let k = 0.5 * rho * v0 * area_f * cl;
    assert_rel(a[0][0], -rho * v0 * area_c * 0.82 * 1.1 / m, 1e-9, "X_u");
    assert_rel(a[0][3], -g * th.cos(), 1e-9, "X_θ");
    assert_rel(a[1][1], -k / m, 1e-9, "Z_w");
    assert_rel(a[1][2], v0 - k * xf / m, 1e-9, "Z_q");
    assert_rel(a[1][3], -g * th.sin(), 1e-9, "Z_θ");
    assert_rel(a[2][1], -k * xf / iyy, 1e-9, "M_w");
    assert_rel(a[2][2], -k * xf * xf / iyy, 1e-9, "M_q");
    assert_eq!(v["vehicle"], "fast-pitched");
}

#[test]
fn bad_vehicles_exit_2_with_a_clear_message() {
    let dir = std::env::temp_dir().join(format!("hssv-analyze-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let base =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/fast-pitched.toml"))
            .unwrap();
    let cases = [
        ("mass = 2.0", "mass = 0.0", "mass must be > 0"),
        ("mass = 2.0", "", "missing field `mass`"),
        ("speed = 6.2", "speed = 6.2\nspeeed = 1.0", "unknown field `speeed`"),
        ("l_fin = 0.0307", "l_fin = 0.2", "l_cav (0.2) and l_fin (0.2) must differ"),
        ("cav_limit_deg = 10.0", "cav_limit_deg = 0.0", "cav_limit_deg must be > 0"),
        ("iyy = 0.0077", "iyy = nan", "iyy must be a finite number"),
    ];
    for (i, (from, to, want)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.toml"));
        std::fs::write(&path, base.replace(from, to)).unwrap();
        let out = hssv(&["analyze", "--vehicle", path.to_str().unwrap(), "--json"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{to}: {err}");
        assert!(err.contains(want), "{to}: {err}");
        assert!(out.stdout.is_empty());
    }
    for (args, want) in [
        (vec!["analyze", "--vehicle", "no-such-preset"], "unknown vehicle preset"),
        (vec!["analyze", "--vehicle", "/nonexistent/v.toml"], "/nonexistent/v.toml"),
        (
            vec!["analyze", "--vehicle", "tunnel-scale-2015", "--trim", "hover"],
            "[possible values: free, supported]",
        ),
    ] {
        let out = hssv(&args);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        assert!(String::from_utf8_lossy(&out.stderr).contains(want), "{args:?}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
