// Robustness to the fin lift slope, an estimate in the docs/model.md (§2: 3.0 /rad): the
// paper's steps with C_Lα 20% low and 20% high, one run each.
describe("Five 5° steps with fin lift slope ±20% (2.4 and 3.6 /rad)");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);
sweep("vehicle.fin_cl_alpha", [2.4, 3.6]);

settle(2.0);
for i in 0..5 {
    segment(`step ${i + 1}`);
    pitch_to(deg(5.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}

expect("overshoot_pct_max", "<", 25.0);
expect("cav_deflection_max_deg", "<", 9.0);
settles_within(2.5, deg(0.5));
