// Card 5: tunnel speed × outer-loop gain scale, relative to the controller's own gain.
describe("Grid: two tunnel speeds × three outer-loop gain scales");
vehicle("tunnel-scale-2015");  controller("reference");
scale("controller.outer_kp", param("gain_scale", 1.0));
settle(1.0);  pitch_to(deg(3.0));  hold(4.0);
expect("overshoot_pct_max", "<", 40.0);
// The grid varies its names in the order written: speed slowest, then the gain scale.
sweep_grid(#{ tunnel_speed: [4.0, 4.39], gain_scale: [0.8, 1.0, 1.2] });
