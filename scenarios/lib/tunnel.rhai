// Shared pieces of the tunnel campaign's cards (scenarios/tunnel/08_shared_*.rhai).

/// The campaign's vehicle, controller and speed.
fn setup() {
    vehicle("tunnel-scale-2015");
    controller("reference");
    tunnel_speed(4.39);
    settle(1.0);
}

/// A step of `deg_up` degrees and back, each held 4 s, with its overshoot checked and the
/// error within `tol_deg` from 3 s after each step.
fn checked_step(deg_up, tol_deg) {
    let first = theta_ref();
    pitch_to(deg(deg_up));  hold(4.0);
    pitch_to(first);  hold(4.0);
    expect("overshoot_pct_max", "<", 30.0);
    settles_within(3.0, deg(tol_deg));
}
