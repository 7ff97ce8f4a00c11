// The paper's maneuver (docs/model.md §11) as functions a scenario imports:
//
//     import "paper" as paper;
//     paper::fig12();
//
// A library module only defines functions; the scenario decides what to call.

/// Stage 1: `count` step-up/step-down pitch commands, each level held `hold_s`
/// seconds, every pair in its own segment "step 1", "step 2", …
fn step_train(count, amplitude, hold_s) {
    for i in 0..count {
        segment(`step ${i + 1}`);
        pitch_to(amplitude);
        hold(hold_s);
        pitch_to(0.0);
        hold(hold_s);
    }
}

/// Stage 2: θ_ref = 0 with the gust generator on for `duration_s`, in segment "gust".
fn gust_stage(freq_hz, amplitude, duration_s) {
    segment("gust");
    pitch_to(0.0);
    gust_on(freq_hz, amplitude);
    hold(duration_s);
    gust_off();
}

/// The whole Fig. 12 maneuver with the paper's defaults: tunnel at 4.39 m/s,
/// settle 2 s, five +5° steps held 4 s, then a 1° gust at 0.5 Hz for 20 s (62 s).
fn fig12() {
    tunnel_speed(4.39);
    settle(2.0);
    step_train(5, deg(5.0), 4.0);
    gust_stage(0.5, deg(1.0), 20.0);
}

/// The expectations the paper's figures support for the reference controller.
fn fig12_expectations() {
    expect("overshoot_pct_max", "<", 20.0);
    expect_in("gust", "gust_pitch_rms_deg", "<", 1.5);
    settles_within(2.0, deg(0.5));
    expect("fit_theta_pct", ">", 90.0);
}
