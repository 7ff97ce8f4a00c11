// The paper's own validation, automated (docs/model.md §7): with the random parts of the
// simulated transducer off, the hybrid loop must reproduce the nonlinear
// prediction of the same maneuver, and the step response must settle cleanly.
describe("Hybrid loop vs nonlinear prediction, noise off: Fig. 12 steps");
vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);
set("backend.noise", false);

settle(2.0);
segment("steps");
for i in 0..3 {
    pitch_to(deg(5.0));  hold(4.0);
    pitch_to(deg(0.0));  hold(4.0);
}

// Measured: fit θ 98%, fit q 96%, overshoot 9.4%, settling 2.0 s (docs/model.md §11 ≈ 11%).
expect("fit_theta_pct", ">", 95.0);
expect("fit_q_pct", ">", 90.0);
expect("overshoot_pct_max", "<", 15.0);
expect("settling_time_s_max", "<", 3.0);
expect("steady_state_error_deg_max", "<", 0.05);
