// Gust rejection across the gust generator's frequencies, in one run: θ_ref = 0 and
// a 1° gust at each frequency for at least 8 s (and 4 cycles), then 2 s calm.
// Only the 0.5 Hz bound is the paper's (§11: about 0.9° RMS); the others are guard
// rails to tighten once the nightly baseline has been recorded.
describe("Gust rejection from 0.25 Hz to 4 Hz, 1° amplitude");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);

settle(2.0);
for f in [0.25, 0.5, 1.0, 2.0, 4.0] {
    let label = `gust ${f} Hz`;
    segment(label);
    gust_on(f, deg(1.0));
    let cycles = 4.0 / f;
    hold(if cycles > 8.0 { cycles } else { 8.0 });
    gust_off();
    hold(2.0);
    let bound = if f == 0.5 { 1.5 } else { 3.0 };
    expect_in(label, "gust_pitch_rms_deg", "<", bound);
}

expect("cav_deflection_max_deg", "<", 10.0);
always("theta", "abs<", deg(6.0));
