// Card 2: a gust on, then off: the RMS while it blows, and the recovery after.
describe("1° gust at 0.5 Hz for 16 s, then 6 s of recovery");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
settle(2.0);
segment("gust");      gust_on(0.5, deg(1.0));  hold(16.0);  gust_off();
segment("recovery");  hold(6.0);
expect_in("gust", "gust_pitch_rms_deg", "<", 1.5);
expect_in("gust", "gust_response_amp_deg", "<", 2.0);
always_in("recovery", 3.0, "theta", "abs<", deg(0.5));
