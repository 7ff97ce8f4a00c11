// Robustness of the pitch steps to the fin lift slope (±10%, uniform) and the pitch
// inertia (5%, normal): 50 samples drawn from the plan's seed, each with its own noise seed,
// judged as a campaign. Measured with seed 2026: overshoot p50 13.9%, p95 16.4%, worst
// 18.5%; cavitator at most 2.6°; all 50 runs pass (95% lower bound 94.9%).
describe("Five +5° pitch steps over 50 samples of fin lift and pitch inertia");

import "paper" as paper;

vehicle("tunnel-scale-2015");
controller("reference");
tunnel_speed(4.39);
seed(2026);

settle(2.0);
paper::step_train(5, deg(5.0), 4.0);

expect("overshoot_pct_max", "<", 25.0);
expect("cav_deflection_max_deg", "<", 10.0);

monte_carlo(50, #{ "vehicle.fin_cl_alpha": uniform_rel(0.10),
                   "vehicle.iyy": normal_rel(0.05) });

// The campaign's judge: the distribution, not each run (the runs' own checks still count
// towards the pass fraction).
expect_campaign("overshoot_pct_max", "p95", "<", 20.0);
expect_campaign("cav_deflection_max_deg", "worst", "<", 5.0);
expect_pass_fraction(0.9, 0.95);
