//! The message bodies of the recorded channels (`schema.rs` names their fields), written by
//! the recorder into its chunks and by the live Foxglove channels into their frames: one
//! encoding and one clock, so a live message and a recorded one of the same sample are the
//! same bytes. `/sample` and `/prediction` are CDR in the order of their schema's fields;
//! `/events` is JSON (`foxglove.Log`): a few messages a run, which every reader of the run's
//! events (the API, the dashboard) parses as they are.

use super::cdr::Cdr;
use super::json::{Json, key};
use super::schema::Level;
use sim::engine::Sample;

/// Name written into `foxglove.Log` messages.
pub const LOG_NAME: &str = "hssv.runner";

/// The `/sample` message of `smp` (`hssv_msgs/msg/Sample`), appended to `buf`.
#[inline]
pub fn sample_cdr(buf: &mut Vec<u8>, smp: &Sample) {
    let o = &smp.obs;
    let mut c = Cdr::new(buf);
    c.f64(smp.t);
    c.f32(o.state.theta.to_degrees());
    c.f32(o.state.q.to_degrees());
    c.f32(o.state.u);
    c.f32(o.state.w);
    c.f32(smp.theta_ref.to_degrees());
    c.f32(smp.q_ref.to_degrees());
    c.f32(smp.cmd.cav.to_degrees());
    c.f32(o.surfaces.cav.to_degrees());
    c.f32(smp.cmd.fin.to_degrees());
    c.f32(o.surfaces.fin.to_degrees());
    c.f32(o.forces.cav);
    c.f32(o.forces.fin);
    c.f32(o.gust_angle.to_degrees());
    c.f32(smp.gust.amplitude.to_degrees());
    c.f32(smp.gust.frequency_hz);
    for &n in &o.counts {
        c.i32(n);
    }
    c.u32(o.status);
    c.bool(smp.saturated);
    c.bool(smp.gust.on);
}

/// The `/prediction` message of the prediction's sample `p` (`hssv_msgs/msg/Prediction`),
/// appended to `buf`.
#[inline]
pub fn prediction_cdr(buf: &mut Vec<u8>, p: &Sample) {
    let mut c = Cdr::new(buf);
    c.f64(p.t);
    c.f32(p.obs.state.theta.to_degrees());
    c.f32(p.obs.state.q.to_degrees());
    c.f32(p.obs.surfaces.cav.to_degrees());
    c.f32(p.obs.forces.cav);
    c.f32(p.obs.forces.fin);
}

/// One reading of the tunnel's conditions as the `/conditions` channel records it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ConditionsMsg {
    pub t_s: f64,
    pub speed_m_s: f64,
    pub static_pressure_pa: f64,
    pub water_temp_c: f64,
    pub cavity_pressure_pa: f64,
    pub sigma: f64,
    pub cavity_established: bool,
    pub ventilated: bool,
}

/// The `/conditions` message of `m` (`hssv_msgs/msg/Conditions`), appended to `buf`.
pub fn conditions_cdr(buf: &mut Vec<u8>, m: &ConditionsMsg) {
    let mut c = Cdr::new(buf);
    c.f64(m.t_s);
    c.f32(m.speed_m_s);
    c.f32(m.static_pressure_pa);
    c.f32(m.water_temp_c);
    c.f32(m.cavity_pressure_pa);
    c.f64(m.sigma);
    c.bool(m.cavity_established);
    c.bool(m.ventilated);
}

/// The `/notes` message (`foxglove.Log`, level info, the author as its `name`) stamped `ns`,
/// appended to `buf`.
pub fn note_json(buf: &mut Vec<u8>, ns: u64, author: &str, text: &str) {
    let mut j = Json::new(buf);
    j.time(key!("timestamp"), ns);
    j.int(key!("level"), Level::Info as u8);
    j.str(key!("message"), text);
    j.str(key!("name"), author);
    j.str(key!("file"), "");
    j.int(key!("line"), 0u32);
    j.close();
}

/// The `/events` message (`foxglove.Log`) stamped `ns`.
fn log(j: &mut Json<'_>, ns: u64, level: Level, message: &str) {
    j.time(key!("timestamp"), ns);
    j.int(key!("level"), level as u8);
    j.str(key!("message"), message);
    j.str(key!("name"), LOG_NAME);
    j.str(key!("file"), "");
    j.int(key!("line"), 0u32);
}

/// The `/events` message stamped `ns` (ns since the Unix epoch on the live channels), appended to `buf`.
pub fn log_json(buf: &mut Vec<u8>, ns: u64, level: Level, message: &str) {
    let mut j = Json::new(buf);
    log(&mut j, ns, level, message);
    j.close();
}
