// Benchmark load: the paper's Fig. 12 maneuver (62 s) swept over 100 seeds, each
// run recorded. Used by runner/campaign/benches/sweep.rs; not part of the regression suite.
import "paper" as paper;

describe("Fig. 12 maneuver over 100 seeds (benchmark)");
paper::fig12();
let seeds = [];
for s in 1..=100 { seeds.push(s); }
sweep("seed", seeds);
paper::fig12_expectations();
