// A loop delay sweep whose campaign checks compare its points: the predicted margins
// (docs/model.md §10) shrink as the delay grows, and no point keeps more gain margin than
// the paper's 0.1 s (the first point); every point still passes its own steps and floors.
describe("Loop delay 0.1 to 0.15 s: margins shrink with the delay, steps still pass");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
settle(1.0);  pitch_to(deg(3.0));  hold(3.0);  pitch_to(deg(0.0));  hold(3.0);
expect("overshoot_pct_max", "<", 40.0);
expect("predicted_inner_phase_margin_deg", ">", 30.0);
sweep("backend.delay_s", [0.1, 0.125, 0.15]);
expect_trend("predicted_inner_phase_margin_deg", "decreasing", "backend.delay_s");
expect_trend("predicted_delay_margin_ms", "decreasing", "backend.delay_s");
expect_vs_point("each", "predicted_inner_gain_margin_db", "<=", 0);
