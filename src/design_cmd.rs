//! `hssv design`: a vehicle and a weights file → an H∞ controller file, its report and figures.

use std::path::PathBuf;

/// Arguments of `hssv design`.
#[derive(clap::Args)]
pub struct DesignArgs {
    /// A vehicle preset (e.g. tunnel-scale-2015) or a vehicle TOML file (e.g. from `hssv identify`).
    #[arg(long)]
    pub vehicle: String,
    /// The weights file (TOML; see scenarios/design/reference-weights.toml).
    #[arg(long)]
    pub weights: PathBuf,
    /// Write the controller JSON here (default: print it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the offline HTML report here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// Print the design's figures as JSON instead of text.
    #[arg(long)]
    pub json: bool,
}

fn write(path: &PathBuf, text: &str) -> model::Result<()> {
    std::fs::write(path, text).map_err(|source| model::Error::Io { path: path.display().to_string(), source })
}

fn text(s: &design::DesignSummary) -> String {
    let o = |v: Option<f64>, d: usize| v.map_or("—".into(), |v| format!("{v:.d$}"));
    let m = &s.margins;
    let mut t = format!(
        "controller {} ({})\n\
         γ = {:.5} (bracket [{:.5}, {:.5}], {} tests); central controller at γ = {:.5}\n\
         plant order {}, controller order {}\n\
         inner loop: stable {}, gain margin {}, phase margin {}°, crossover {} rad/s, max |S| {:.3}\n\
         outer loop: stable {}, gain margin {}, phase margin {}°, crossover {} rad/s\n",
        s.controller,
        s.controller_hash,
        s.gamma,
        s.gamma_infeasible,
        s.gamma,
        s.iterations,
        s.controller_gamma,
        s.plant_order,
        s.controller_order,
        m.inner_stable,
        o(m.inner_gain_margin, 2),
        o(m.inner_phase_margin_deg, 1),
        o(m.inner_gain_crossover_rad_s, 2),
        m.sensitivity_peak,
        m.outer_stable,
        o(m.outer_gain_margin, 2),
        o(m.outer_phase_margin_deg, 1),
        o(m.outer_gain_crossover_rad_s, 2),
    );
    if let Some(p) = &s.maneuver {
        t += &format!(
            "paper maneuver (nonlinear): overshoot {}%, rise {} s, gust pitch RMS {}°\n",
            o(p.overshoot_pct, 1),
            o(p.rise_time_s, 3),
            o(p.gust_pitch_rms_deg, 3)
        );
    }
    t
}

/// Runs the design; what to print on success.
pub fn run(args: &DesignArgs) -> model::Result<String> {
    let err = |e: design::DesignError| model::Error::Config(e.to_string());
    let vehicle = model::vehicle::Vehicle::load(&args.vehicle)?;
    let weights = design::Weights::load(&args.weights).map_err(err)?;
    let d = design::design(&design::DesignInput {
        vehicle: &vehicle,
        vehicle_label: args.vehicle.clone(),
        weights: &weights,
        weights_label: args.weights.display().to_string(),
        predict_maneuver: true,
    })
    .map_err(err)?;
    if let Some(path) = &args.report {
        write(path, &d.html(&weights))?;
    }
    let figures = if args.json {
        serde_json::to_string_pretty(&d.summary).expect("the summary always serialises")
    } else {
        text(&d.summary)
    };
    Ok(match &args.out {
        Some(path) => {
            write(path, &d.json)?;
            figures
        }
        // Without --out the controller file is the output; the figures go to stderr.
        None => {
            eprintln!("{figures}");
            d.json
        }
    })
}
