// Card 1: a staircase up and down in 2° steps, each step's settling checked on its own.
describe("Staircase 0 → 6° → 0 in 2° steps, per-step settling");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
settling_band(#{ pct: 10.0, abs: deg(0.3) });
settle(2.0);
let levels = [2.0, 4.0, 6.0, 4.0, 2.0, 0.0];
for level in levels { pitch_to(deg(level));  hold(4.0); }
for i in 0..levels.len() { expect_step(i, "settling_time_s_max", "<", 3.5); }
expect("overshoot_pct_max", "<", 30.0);
