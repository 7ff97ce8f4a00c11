// 9° steps, the largest the paper's controller takes without cavitator saturation
// (§10, §11: peak |δc| about 5.2° against the ±10° limit).
describe("Three 0 → 9° → 0 pitch steps: no cavitator saturation");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(2.0);
for i in 0..3 {
    segment(`9 deg step ${i + 1}`);
    pitch_to(deg(9.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}

expect("cav_deflection_max_deg", "<", 8.0);
expect("saturation_fraction", "<=", 0.0);
always("cav", "abs<", deg(10.0));
expect("overshoot_pct_max", "<", 20.0);
settles_within(2.0, deg(0.9));   // 10% of the step
