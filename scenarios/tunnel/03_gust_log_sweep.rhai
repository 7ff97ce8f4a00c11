// Card 3: gust rejection at log-spaced frequencies (a factor of 2 apart), each with its
// own bound, looser as the frequency nears the loop's bandwidth.
describe("Gust frequency sweep 0.25–2 Hz, per-point RMS bounds");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
let f = param("gust_hz", 0.5);
settle(2.0);
segment("gust");  gust_on(f, deg(1.0));  hold(4.0 / f);  gust_off();
hold(1.0);
expect_in("gust", "gust_pitch_rms_deg", "<", 0.8 + 0.8 * f);
let fs = [];
for i in 0..4 { fs.push(0.25 * 2.0 ** i); }
sweep("gust_hz", fs);
