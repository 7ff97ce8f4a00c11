// Gust rejection at the paper's 0.5 Hz with θ_ref = 0 (§11: about 0.9° pitch RMS
// with a 1° gust), for 30 s so that the statistics settle.
describe("θ_ref = 0, 1° gust at 0.5 Hz for 30 s");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(2.0);
segment("gust");
gust_on(0.5, deg(1.0));
hold(30.0);
gust_off();
segment("calm");
hold(5.0);

expect_in("gust", "gust_pitch_rms_deg", "<", 1.5);
expect_in("gust", "gust_pitch_p2p_deg", "<", 4.5);
expect("cav_deflection_max_deg", "<", 10.0);
// Back to trim after the gust: |θ| peaks at 0.24–0.34° (the pitch noise) over seeds 1–6.
always_in("calm", 3.0, "theta", "abs<", deg(0.6));
