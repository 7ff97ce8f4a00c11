// Card 10: a loop delay of 1.5× the paper's, relative to the backend's nominal: the run
// must still pass, with margins reduced from the nominal delay's but above the rig's floors.
describe("Loop delay × 1.5: still stable and settled, margins reduced but above the floors");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
scale("backend.delay_s", param("delay_scale", 1.5));
settle(2.0);
for i in 0..3 { pitch_to(deg(5.0));  hold(4.0);  pitch_to(deg(0.0));  hold(4.0); }
expect("overshoot_pct_max", "<", 40.0);
settles_within(3.0, deg(0.5));
expect("predicted_inner_phase_margin_deg", ">", 30.0);
expect("predicted_inner_gain_margin_db", ">", 6.0);
// The nominal delay beside it: the margins (docs/model.md §10) shrink as the delay grows.
sweep("delay_scale", [1.0, 1.5]);
expect_trend("predicted_inner_phase_margin_deg", "decreasing", "delay_scale");
expect_vs_point(1, "predicted_inner_gain_margin_db", "<", 0);
