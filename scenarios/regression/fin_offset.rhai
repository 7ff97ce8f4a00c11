// A constant fin offset is a constant pitch-moment disturbance: the controller's
// low-frequency sensitivity (§10: |S| < 0.04) must bring θ back to the reference.
describe("θ_ref = 0 with a 2° fin offset, then 5° steps with it");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(2.0);
segment("offset");
fin_offset(deg(2.0));
hold(8.0);
segment("steps with offset");
for i in 0..2 {
    pitch_to(deg(5.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}
segment("offset removed");
fin_offset(0.0);
hold(6.0);

// |θ| peaks at 0.24–0.40° over seeds 1–6: the default pitch noise, not the offset.
always_in("offset", 4.0, "theta", "abs<", deg(0.6));
always_in("offset removed", 4.0, "theta", "abs<", deg(0.6));
expect_in("steps with offset", "overshoot_pct_max", "<", 25.0);
settles_within(2.0, deg(0.5));
