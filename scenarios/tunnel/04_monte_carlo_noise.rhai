// Card 4: 300 seeds over the hydrodynamic noise and the gust's phase, judged with a
// confidence bound: at least 90% of such runs pass, with 95% confidence.
describe("300-sample Monte Carlo over noise level and gust phase, one step each");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
seed(34);
let phase = param("gust_phase", 0.0);
gust_on(0.5, deg(0.2), phase);
settle(0.5);  pitch_to(deg(2.0));  hold(1.5);  gust_off();  hold(0.5);
expect("overshoot_pct_max", "<", 60.0);
monte_carlo(300, #{ "backend.hydro_noise_n_rms": uniform(0.0, 0.2), gust_phase: uniform(0.0, 6.283) });
expect_pass_fraction(0.9, 0.95);
