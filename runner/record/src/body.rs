//! The JSON bodies of the recorded channels (`schema.rs` names their fields), written by the
//! recorder into its chunks and by the live Foxglove channels into their frames: one encoding,
//! so a live message and a recorded one of the same sample are the same bytes.

use super::json::{Json, key};
use super::schema::Level;
use sim::engine::Sample;

/// Name written into `foxglove.Log` messages.
pub const LOG_NAME: &str = "hssv.runner";

/// The `/sample` message of `smp` (`hssv.Sample`).
#[inline]
pub(super) fn sample(j: &mut Json<'_>, smp: &Sample) {
    let o = &smp.obs;
    let c = &o.counts;
    j.f64(key!("t_s"), smp.t);
    j.f64(key!("theta_deg"), o.state.theta.to_degrees());
    j.f64(key!("q_deg_s"), o.state.q.to_degrees());
    j.f64(key!("u_m_s"), o.state.u);
    j.f64(key!("w_m_s"), o.state.w);
    j.f64(key!("theta_ref_deg"), smp.theta_ref.to_degrees());
    j.f64(key!("q_ref_deg_s"), smp.q_ref.to_degrees());
    j.f64(key!("cav_cmd_deg"), smp.cmd.cav.to_degrees());
    j.f64(key!("cav_deg"), o.surfaces.cav.to_degrees());
    j.f64(key!("fin_cmd_deg"), smp.cmd.fin.to_degrees());
    j.f64(key!("fin_deg"), o.surfaces.fin.to_degrees());
    j.bool(key!("saturated"), smp.saturated);
    j.f64(key!("cav_n"), o.forces.cav);
    j.f64(key!("fin_n"), o.forces.fin);
    j.f64(key!("gust_angle_deg"), o.gust_angle.to_degrees());
    j.bool(key!("gust_on"), smp.gust.on);
    j.f64(key!("gust_amplitude_deg"), smp.gust.amplitude.to_degrees());
    j.f64(key!("gust_frequency_hz"), smp.gust.frequency_hz);
    j.int(key!("fx_counts"), c[0]);
    j.int(key!("fy_counts"), c[1]);
    j.int(key!("fz_counts"), c[2]);
    j.int(key!("tx_counts"), c[3]);
    j.int(key!("ty_counts"), c[4]);
    j.int(key!("tz_counts"), c[5]);
    j.int(key!("status"), o.status);
}

/// The `/prediction` message of the prediction's sample `p` (`hssv.Prediction`).
#[inline]
pub(super) fn prediction(j: &mut Json<'_>, p: &Sample) {
    j.f64(key!("t_s"), p.t);
    j.f64(key!("theta_deg"), p.obs.state.theta.to_degrees());
    j.f64(key!("q_deg_s"), p.obs.state.q.to_degrees());
    j.f64(key!("cav_deg"), p.obs.surfaces.cav.to_degrees());
    j.f64(key!("cav_n"), p.obs.forces.cav);
    j.f64(key!("fin_n"), p.obs.forces.fin);
}

/// The `/events` message (`foxglove.Log`) stamped `ns`.
pub(super) fn log(j: &mut Json<'_>, ns: u64, level: Level, message: &str) {
    j.time(key!("timestamp"), ns);
    j.int(key!("level"), level as u8);
    j.str(key!("message"), message);
    j.str(key!("name"), LOG_NAME);
    j.str(key!("file"), "");
    j.int(key!("line"), 0u32);
}

/// The `/sample` message of `smp`, appended to `buf` (the live channels).
pub fn sample_json(buf: &mut Vec<u8>, smp: &Sample) {
    let mut j = Json::new(buf);
    sample(&mut j, smp);
    j.close();
}

/// The `/prediction` message of `p`, appended to `buf`.
pub fn prediction_json(buf: &mut Vec<u8>, p: &Sample) {
    let mut j = Json::new(buf);
    prediction(&mut j, p);
    j.close();
}

/// The `/events` message stamped `ns` (ns since the Unix epoch on the live channels), appended to `buf`.
pub fn log_json(buf: &mut Vec<u8>, ns: u64, level: Level, message: &str) {
    let mut j = Json::new(buf);
    log(&mut j, ns, level, message);
    j.close();
}
