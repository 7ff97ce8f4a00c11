// Ramps of the pitch reference (5° in 2 s and back), held between: the tracking
// error stays small and there is no saturation.
describe("Pitch ramps 0 → 5° → −5° → 0 over 2 s each");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(2.0);
segment("ramps");
ramp_to(deg(5.0), 2.0);   hold(3.0);
ramp_to(deg(-5.0), 4.0);  hold(3.0);
ramp_to(deg(0.0), 2.0);   hold(3.0);

// The cascade follows a ramp with a lag: 0.87° RMS over the segment for every seed.
expect_in("ramps", "tracking_rms_deg", "<", 1.1);
expect("cav_deflection_max_deg", "<", 8.0);
between(5.0, 6.0, "theta_err", "abs<", deg(0.5));   // settled on the first plateau
