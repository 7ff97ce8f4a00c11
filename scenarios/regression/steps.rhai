// Pitch steps of several sizes and both signs, each held 4 s: the tracking the
// nightly suite guards (docs/model.md §11: about 11% overshoot, 0.6 s rise for 5° steps).
describe("Staircase of pitch steps: 2°, 5°, −3°, 0°, −5°, 0°");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(2.0);
segment("steps");
for target in [2.0, 5.0, -3.0, 0.0, -5.0, 0.0] {
    pitch_to(deg(target));
    hold(4.0);
}

// Bounds measured over seeds 1–6 with the default noise (overshoot 14–26%: the
// 0.1° pitch noise is a large share of the 2° and 3° steps; rise 0.6–0.84 s), with margin.
// Settling to the 0.1° band and the q fit are judged without noise in model_agreement.rhai.
expect("overshoot_pct_max", "<", 35.0);
expect("rise_time_s_max", "<", 1.2);
expect("steady_state_error_deg_max", "<", 0.1);
settles_within(2.0, deg(0.5));
expect("fit_theta_pct", ">", 90.0);
