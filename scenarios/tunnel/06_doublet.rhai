// Card 6: a doublet with a ramp-in, and the peak pitch rate it may reach.
describe("Ramp-in to 2°, doublet ±2°, pitch rate within 60°/s");
vehicle("tunnel-scale-2015");  controller("reference");  tunnel_speed(4.39);
settle(1.0);
ramp_to(deg(2.0), 1.0);  hold(3.0);
pitch_to(deg(-2.0));  hold(3.0);
pitch_to(deg(2.0));  hold(3.0);
ramp_to(deg(0.0), 1.0);  hold(2.0);
expect("pitch_rate_max_deg_s", "<", 60.0);
always("q", "abs<", deg(60.0));
expect("cav_rate_max_deg_s", "<", 200.0);
expect("fin_rate_max_deg_s", "<", 200.0);
