// The paper's Fig. 12 maneuver (docs/model.md §11): five pitch steps, then
// gust rejection. 2 s settle + 5 × (4 s at +5°, 4 s at 0°) + 20 s of gust = 62 s.
describe("Fig. 12: five +5° pitch steps, then a 1° gust at 0.5 Hz");

vehicle("tunnel-scale-2015");
controller("reference");
backend("sim");
tunnel_speed(4.39);

settle(2.0);
for i in 0..5 {
    segment(`step ${i + 1}`);
    pitch_to(deg(5.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}
segment("gust");
gust_on(0.5, deg(1.0));  hold(20.0);  gust_off();

// What the paper's figures show for the reference controller (§11: about 11%
// overshoot, 0.6 s rise, 0.9° pitch RMS in the gust), with margin.
expect("overshoot_pct_max", "<", 20.0);
expect_in("gust", "gust_pitch_rms_deg", "<", 1.5);
settles_within(2.0, deg(0.5));      // after every step, |θ_ref − θ| < 0.5° from 2 s on
expect("fit_theta_pct", ">", 90.0); // agreement with the nonlinear prediction
