// Five times the default unmodelled hydrodynamic force and sensor noise (§8:
// 0.05 N RMS at 3–15 Hz, 0.01 N and 0.001 N m): tracking must still hold.
describe("Pitch steps under 5× hydrodynamic and sensor noise");

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);
seed(7);
set("backend.hydro_noise_n_rms", 0.25);
set("backend.sensor_noise_force_n_rms", 0.05);
set("backend.sensor_noise_torque_nm_rms", 0.005);

settle(2.0);
for i in 0..3 {
    segment(`step ${i + 1}`);
    pitch_to(deg(5.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}

// Five times the noise gives about 0.5° RMS of pitch noise: over seeds 1–6 the
// overshoot (28–43%) and the post-step error peaks (1.4–1.8°) are the noise's own.
// What must hold is the mean tracking, no saturation and the bounded excursions.
expect("overshoot_pct_max", "<", 60.0);
expect("steady_state_error_deg_max", "<", 0.4);
expect("cav_deflection_max_deg", "<", 10.0);
expect("saturation_fraction", "<", 0.01);
settles_within(2.0, deg(2.5));
