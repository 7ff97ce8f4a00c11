//! The recorded runs an identification reads: `/sample` messages turned back into SI
//! units and radians, forces from the raw counts (absolute when the run carries the
//! transducer's no-flow zero), and the run's geometry and operating point.

use crate::error::{Error, Result};
use model::vehicle::VehicleConfig;
use plan::Plan;
use record::Recording;
use serde_json::Value;
use sim::transducer::{Counts, Mount, Wrench};
use std::path::{Path, PathBuf};

/// One recorded sample, radians and newtons, body axes.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Point {
    /// Time from run start, s.
    pub t: f64,
    pub cav_cmd: f64,
    pub cav: f64,
    pub fin_cmd: f64,
    pub fin: f64,
    pub gust_on: bool,
    pub gust_freq_hz: f64,
    /// Axial force X (cavitator + fins), N: absolute with a no-flow zero, else raw.
    pub x: f64,
    /// Cavitator and fin z-forces split from the transducer (docs/model.md §6), N.
    pub z_cav: f64,
    pub z_fin: f64,
}

/// One run, ready to fit.
#[derive(Clone, Debug)]
pub struct RunData {
    /// The file it came from.
    pub path: PathBuf,
    pub scenario: String,
    pub backend: String,
    pub points: Vec<Point>,
    /// The forces are absolute (the run carries the transducer's no-flow zero).
    pub absolute: bool,
    /// Dynamic pressure ½ρV² of the run, Pa.
    pub qbar: f64,
    /// Tunnel speed of the run, m/s.
    pub speed: f64,
    /// The trim (rest) deflections the open-loop commands are relative to, rad.
    pub rest_cav: f64,
    pub rest_fin: f64,
}

/// Every `.mcap` file named, or inside a named folder (sorted), at least one.
pub fn recordings(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|source| model::Error::Io { path: p.display().to_string(), source })?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.extension().is_some_and(|x| x == "mcap"))
                .collect();
            if found.is_empty() {
                return Err(model::Error::Config(format!(
                    "{}: no .mcap recording in this folder",
                    p.display()
                ))
                .into());
            }
            found.sort();
            out.extend(found);
        } else {
            out.push(p.clone());
        }
    }
    if out.is_empty() {
        return Err(
            model::Error::Config("no recording given: name MCAP files or folders of them".into()).into()
        );
    }
    Ok(out)
}

/// The vehicle a run flew, as recorded (`vehicle_toml`), else its plan's vehicle by name.
pub fn flown_vehicle(rec: &Recording, path: &Path) -> Result<VehicleConfig> {
    let meta = rec.metadata.get(record::RUN);
    if let Some(text) = meta.and_then(|m| m.get("vehicle_toml")) {
        return Ok(VehicleConfig::from_toml(text, &path.display().to_string())?);
    }
    let plan = plan_of(rec, path)?;
    Ok(plan.config.vehicle_config()?)
}

fn plan_of(rec: &Recording, path: &Path) -> Result<Plan> {
    let shown = path.display();
    let text = rec
        .metadata
        .get(record::RUN)
        .and_then(|m| m.get("plan"))
        .ok_or_else(|| Error::Recording(format!("{shown}: no `run` metadata with the plan")))?;
    Plan::from_json(text).map_err(|e| Error::Recording(format!("{shown}: {e}")))
}

/// Reads one recording, normalising with `base`'s geometry and mount (docs/model.md §6).
pub fn load(path: &Path, rec: &Recording, base: &VehicleConfig) -> Result<RunData> {
    let shown = path.display().to_string();
    let plan = plan_of(rec, path)?;
    let flown = flown_vehicle(rec, path).ok();
    let speed = plan.config.tunnel_speed_m_s.or(flown.as_ref().map(|v| v.speed)).unwrap_or(base.speed);
    let vehicle = base.build()?;
    let mount = Mount::of(&vehicle);
    let meta = rec.metadata.get(record::RUN);
    let zero: Option<Counts> = match meta.and_then(|m| m.get("no_flow_zero_counts")) {
        Some(t) => Some(
            serde_json::from_str(t)
                .map_err(|e| Error::Recording(format!("{shown}: no_flow_zero_counts: {e}")))?,
        ),
        None => None,
    };
    let zero_w = zero.map(|c| mount.to_body(&c)).unwrap_or_default();
    let msgs = rec.topic(record::SAMPLE.topic);
    let mut points = Vec::with_capacity(msgs.len());
    for m in msgs {
        let v = &m.value;
        let t = m.log_time_ns as f64 * 1e-9;
        let f = |k: &str| -> Result<f64> {
            v.get(k).and_then(Value::as_f64).filter(|x| x.is_finite()).ok_or_else(|| {
                Error::Recording(format!("{shown}: the sample at {t:.3} s has no finite `{k}`"))
            })
        };
        let status = f("status")?;
        if status != 0.0 {
            return Err(model::Error::Config(format!(
                "{shown}: the transducer reported status {status} at {t:.3} s: the run's forces are not valid"
            ))
            .into());
        }
        let mut counts: Counts = [0; 6];
        for (i, k) in
            ["fx_counts", "fy_counts", "fz_counts", "tx_counts", "ty_counts", "tz_counts"].iter().enumerate()
        {
            let c = f(k)?;
            if c <= i32::MIN as f64 || c >= i32::MAX as f64 {
                return Err(model::Error::Config(format!(
                    "{shown}: saturated samples: the transducer's {k} is at its full scale at {t:.3} s \
                     (overload); the forces there are unknown"
                ))
                .into());
            }
            counts[i] = c as i32;
        }
        // The loop publishes its first sample before the first transducer read: no counts yet.
        if counts == [0; 6] {
            continue;
        }
        let w: Wrench = mount.to_body(&counts) - zero_w;
        let split = mount.split(&w);
        points.push(Point {
            t,
            cav_cmd: f("cav_cmd_deg")?.to_radians(),
            cav: f("cav_deg")?.to_radians(),
            fin_cmd: f("fin_cmd_deg")?.to_radians(),
            fin: f("fin_deg")?.to_radians(),
            gust_on: v.get("gust_on").and_then(Value::as_bool).unwrap_or(false),
            gust_freq_hz: v.get("gust_frequency_hz").and_then(Value::as_f64).unwrap_or(0.0),
            x: w.force.x,
            z_cav: split.cav,
            z_fin: split.fin,
        });
    }
    if points.len() < 2 {
        return Err(model::Error::Config(format!(
            "{shown}: too few points: the recording has {} samples",
            points.len()
        ))
        .into());
    }
    check_saturation(&shown, &points, &vehicle)?;
    let qbar = 0.5 * base.rho * speed * speed;
    let scenario = meta.and_then(|m| m.get("scenario")).cloned().unwrap_or_else(|| plan.name.clone());
    let backend = meta.and_then(|m| m.get("backend")).cloned().unwrap_or_default();
    Ok(RunData {
        path: path.to_path_buf(),
        scenario,
        backend,
        points,
        absolute: zero.is_some(),
        qbar,
        speed,
        rest_cav: vehicle.trim_surfaces.cav,
        rest_fin: vehicle.trim_surfaces.fin,
    })
}

/// A surface resting on its stop, or commanded beyond it, makes force and servo data
/// meaningless: refuse it and say where.
fn check_saturation(shown: &str, points: &[Point], v: &model::vehicle::Vehicle) -> Result<()> {
    // Recorded angles carry 1e-4° of rounding.
    let margin = 1e-3f64.to_radians();
    for (name, lim, get) in [
        ("cavitator", v.cav_limit, (|p: &Point| (p.cav, p.cav_cmd)) as fn(&Point) -> (f64, f64)),
        ("fin", v.fin_limit, |p: &Point| (p.fin, p.fin_cmd)),
    ] {
        let bad: Vec<&Point> = points
            .iter()
            .filter(|p| {
                let (pos, cmd) = get(p);
                pos.abs() >= lim - margin || cmd.abs() >= lim - margin
            })
            .collect();
        if let Some(first) = bad.first() {
            return Err(model::Error::Config(format!(
                "{shown}: saturated samples: {} samples with the {name} at its ±{:.2}° limit (first at {:.3} s); \
                 rerun the sweep with a smaller amplitude",
                bad.len(),
                lim.to_degrees(),
                first.t
            )).into());
        }
    }
    Ok(())
}
