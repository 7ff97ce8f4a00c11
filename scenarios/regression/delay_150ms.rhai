// A loop delay of 0.15 s instead of the paper's 0.1 s (§8): less phase margin, so
// more overshoot, but the loop must stay stable and settle.
describe("Five 5° steps with 0.15 s loop delay");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);
set("backend.delay_s", 0.15);

settle(2.0);
for i in 0..5 {
    segment(`step ${i + 1}`);
    pitch_to(deg(5.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}

expect("overshoot_pct_max", "<", 40.0);
expect("cav_deflection_max_deg", "<", 10.0);
settles_within(3.0, deg(0.5));
