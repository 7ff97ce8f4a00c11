// The paper's maneuver with the outer (pitch) loop gain K_θ swept around the
// reference controller's 2.0: one run per gain, each stored with its value.
import "paper" as paper;

describe("Fig. 12 maneuver, outer gain K_θ from 1.5 to 3.0");
vehicle("tunnel-scale-2015");
controller("reference");

paper::fig12();
sweep("controller.outer_kp", [1.5, 2.0, 2.5, 3.0]);

// Looser than the paper's figures: the high gains overshoot more.
expect("overshoot_pct_max", "<", 35.0);
expect("cav_deflection_max_deg", "<", 9.0);
expect_in("gust", "gust_pitch_rms_deg", "<", 2.0);
settles_within(3.0, deg(0.5));
