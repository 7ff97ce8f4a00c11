// A staircase of pitch steps swept over the step size (a parameter: 2°, 4° and 6°, so the top
// level is 12°), judged with a settling band tuned to the tunnel's noise: ±5% of the step,
// never tighter than ±0.4° (the default 2% / 0.1° band, and even ±0.3°, is inside the
// simulated transducer's low-frequency noise: steps would report "not settled"). Measured over
// seeds 1–5: every step settles in 0.7–2.0 s (bound 3 s); overshoot reaches 26% on the 2°
// steps, where the noise is a larger share of the step (bound 35%). The last step down is
// checked on its own; the tracking error and the first step's rise time are reported.
describe("A staircase up and down, swept over the step size, with a tuned settling band");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

let size = param("step_deg", 5.0);
settling_band(#{ pct: 5.0, abs: deg(0.4) });

settle(2.0);
for level in [1, 2, 1, 0] {
    pitch_to(deg(size * level));
    hold(4.0);
}

expect("settling_time_s_max", "<", 3.0);
expect("overshoot_pct_max", "<", 35.0);
expect_step(3, "steady_state_error_deg_max", "<", 0.2);
report("tracking_rms_deg");
report_step(0, "rise_time_s_max");

sweep("step_deg", [2.0, 4.0, 6.0]);
