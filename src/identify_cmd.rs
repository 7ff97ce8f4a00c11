//! `hssv identify`: recorded characterisation runs → a fitted vehicle file and a report.

use identify::{Identification, Options, fitted_vehicle, identify, render_report};
use std::path::PathBuf;

/// Arguments of `hssv identify`.
#[derive(clap::Args)]
pub struct IdentifyArgs {
    /// MCAP recordings of characterisation runs, or folders of them (`hssv run --out DIR`).
    #[arg(required = true, value_name = "RUN_OR_MCAP")]
    pub inputs: Vec<PathBuf>,
    /// Base vehicle (preset or TOML): geometry, mount and the values not identified
    /// (default: the vehicle the first run flew).
    #[arg(long)]
    pub vehicle: Option<String>,
    /// Write the fitted vehicle TOML here (default: print it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Write the HTML report (fits plotted against the data) here.
    #[arg(long)]
    pub report: Option<PathBuf>,
    /// ARX orders of the servo model: poles and input coefficients.
    #[arg(long, value_name = "NA,NB", default_value = "2,3")]
    pub arx: String,
    /// Fit C_Z(δc) without the cubic term a3.
    #[arg(long)]
    pub no_cubic: bool,
    /// Print the identification as JSON instead of the summary.
    #[arg(long)]
    pub json: bool,
}

fn options(args: &IdentifyArgs) -> model::Result<Options> {
    let bad =
        || model::Error::Config(format!("--arx {}: expected two whole numbers NA,NB, e.g. 2,3", args.arx));
    let (na, nb) = args.arx.split_once(',').ok_or_else(bad)?;
    let na: usize = na.trim().parse().map_err(|_| bad())?;
    let nb: usize = nb.trim().parse().map_err(|_| bad())?;
    Ok(Options { arx_na: na, arx_nb: nb, cav_cubic: !args.no_cubic, ..Options::default() })
}

fn write(path: &PathBuf, text: &str) -> model::Result<()> {
    std::fs::write(path, text).map_err(|source| model::Error::Io { path: path.display().to_string(), source })
}

fn summary(id: &Identification) -> String {
    let mut s = String::new();
    let e = |x: &identify::Estimate| format!("{:.5} ± {:.5}", x.value, x.std_err);
    if let Some(c) = &id.cavitator {
        s += &format!(
            "cavitator: a0 {}, a1 {}, a2 {}, a3 {} ({} samples)\n",
            c.a0.map_or("kept".into(), |x| e(&x)),
            e(&c.a1),
            e(&c.a2),
            c.a3.map_or("not fitted".into(), |x| e(&x)),
            c.samples
        );
    }
    if let Some(f) = &id.fin {
        s += &format!(
            "fin: cl_alpha {} /rad, cd_alpha2 {} /rad² ({} samples)\n",
            e(&f.cl_alpha),
            e(&f.cd_alpha2),
            f.samples
        );
    }
    if let Some(v) = &id.servo {
        s += &format!(
            "servo ({}): omega {:.3} rad/s, zeta {:.4}, delay {:.3} s, fit {:.2}% on held-out data\n",
            v.surface, v.omega_rad_s, v.zeta, v.delay_s, v.fit_pct
        );
    }
    if let Some(g) = &id.gust {
        s += &format!("gust: amplitude {:.4} deg at the fins\n", g.amplitude_deg);
    }
    for n in &id.notes {
        s += &format!("note: {n}\n");
    }
    s.trim_end().to_string()
}

/// Runs the identification; returns what to print.
pub fn run(args: &IdentifyArgs) -> identify::Result<String> {
    let opts = options(args)?;
    let id = identify(&args.inputs, args.vehicle.as_deref(), &opts)?;
    let (_, toml) = fitted_vehicle(&id, None)?;
    if let Some(p) = &args.report {
        write(p, &render_report(&id, &toml))?;
    }
    let mut out = if args.json {
        serde_json::to_string_pretty(&id).expect("the identification serialises")
    } else {
        summary(&id)
    };
    match &args.out {
        Some(p) => {
            write(p, &toml)?;
            if !args.json {
                out += &format!("\nvehicle: {}", p.display());
            }
        }
        None if !args.json => out = format!("{toml}\n# {}", out.replace('\n', "\n# ")),
        None => {}
    }
    Ok(out)
}
