// Gust rejection at four frequencies, one run each, every run with a bound of its own:
// the frequency and the bound are parameters, paired by sweep_zip. Only the 0.5 Hz bound
// is the paper's (docs/model.md §11: about 0.9° RMS with a 1° gust); the others are guard
// rails. Each run holds the gust for 8 cycles (at least 8 s), then 2 s calm.
describe("Gust rejection at 0.25, 0.5, 1 and 2 Hz, a bound per frequency");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

let f = param("gust_hz", 0.5);
let bound = param("rms_bound_deg", 1.5);

settle(2.0);
segment("gust");
gust_on(f, deg(1.0));
let cycles = 8.0 / f;
hold(if cycles > 8.0 { cycles } else { 8.0 });
gust_off();
hold(2.0);

expect_in("gust", "gust_pitch_rms_deg", "<", bound);
expect("cav_deflection_max_deg", "<", 10.0);
always("theta", "abs<", deg(6.0));

sweep_zip(#{ gust_hz: [0.25, 0.5, 1.0, 2.0], rms_bound_deg: [3.0, 1.5, 3.0, 3.0] });
