//! A plan as text for a person: configuration, timeline with times in seconds and
//! angles in degrees, steps, segments, expectations and sweep points.

use crate::{Action, Event, Loc, Plan};
use std::fmt::Write;

fn deg(rad: f64) -> String {
    format!("{:.3}°", rad.to_degrees())
}

fn line_of(at: &Option<Loc>) -> String {
    match at {
        Some(Loc { line, module: None, .. }) => format!("  (line {line})"),
        Some(Loc { line, module: Some(m), .. }) => format!("  ({m} line {line})"),
        None => String::new(),
    }
}

fn describe(e: &Event) -> String {
    match &e.action {
        Action::PitchRef { theta_ref_rad } => format!("pitch_to {}", deg(*theta_ref_rad)),
        Action::PitchRamp { from_rad, to_rad, duration_s } => {
            format!("ramp {} → {} over {duration_s} s", deg(*from_rad), deg(*to_rad))
        }
        Action::GustOn { freq_hz, amplitude_rad, phase_rad } => {
            let amplitude = amplitude_rad.map_or_else(|| "backend's default amplitude".to_string(), deg);
            let phase =
                if *phase_rad == 0.0 { String::new() } else { format!(", phase {}", deg(*phase_rad)) };
            format!("gust_on {freq_hz} Hz, {amplitude}{phase}")
        }
        Action::GustOff => "gust_off".to_string(),
        Action::FinOffset { offset_rad } => format!("fin_offset {}", deg(*offset_rad)),
        Action::Segment { label } => format!("segment '{label}'"),
        Action::CavTo { rad } => format!("cav_to {}", deg(*rad)),
        Action::SurfaceSine { surface, amplitude_rad, freq_hz, cycles } => {
            format!("{}_sine ±{} at {freq_hz} Hz for {cycles} cycles", surface.name(), deg(*amplitude_rad))
        }
    }
}

impl Plan {
    /// A multi-line description of the plan for `hssv check`.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let c = &self.config;
        let _ = write!(s, "scenario {}", self.name);
        if let Some(d) = &self.description {
            let _ = write!(s, " — {d}");
        }
        let _ = writeln!(s);
        for w in &self.warnings {
            let _ = writeln!(s, "  warning: {w}");
        }
        let trim = match c.trim {
            model::trim::TrimMode::Free => "free",
            model::trim::TrimMode::Supported => "supported",
        };
        let _ = writeln!(
            s,
            "  vehicle {}, controller {}, backend {}, trim {trim}",
            c.vehicle,
            c.controller,
            c.backend.name()
        );
        if self.timeline.open_loop {
            let _ = writeln!(s, "  open loop: no controller in the loop, the vehicle held at trim");
        }
        let speed = c.tunnel_speed_m_s.map_or("from the vehicle".to_string(), |v| format!("{v} m/s"));
        let _ = writeln!(s, "  tunnel speed {speed}, seed {}, record {} Hz", c.seed, c.record_rate_hz);
        for (k, v) in &c.overrides {
            let _ = writeln!(s, "  set {k} = {v}");
        }
        if let Some(p) = &self.point {
            let _ = writeln!(s, "  sweep point {}", p.index);
        }
        let runs = self.run_count();
        let _ =
            writeln!(s, "duration {:.3} s ({runs} run{})", self.duration(), if runs == 1 { "" } else { "s" });
        let _ = writeln!(s, "timeline:");
        for e in &self.timeline.events {
            let _ = writeln!(s, "  {:>9.3} s  {}{}", e.t_s, describe(e), line_of(&e.at));
        }
        let _ = writeln!(s, "  {:>9.3} s  end", self.duration());
        if !self.timeline.steps.is_empty() {
            let _ = writeln!(s, "steps:");
            for st in &self.timeline.steps {
                let seg = st.segment.as_ref().map(|l| format!("  [{l}]")).unwrap_or_default();
                let _ = writeln!(
                    s,
                    "  #{:<3} {:>8.3}–{:.3} s  {} → {}{seg}",
                    st.index,
                    st.t_s,
                    st.end_s,
                    deg(st.from_rad),
                    deg(st.to_rad)
                );
            }
        }
        if let Some(b) = &self.timeline.settling {
            let _ = writeln!(s, "settling band: {}", b.text());
        }
        if !self.timeline.segments.is_empty() {
            let _ = writeln!(s, "segments:");
            for sg in &self.timeline.segments {
                let _ = writeln!(s, "  {:>9.3}–{:.3} s  '{}'", sg.start_s, sg.end_s, sg.label);
            }
        }
        if !self.expectations.is_empty() {
            let _ = writeln!(s, "expectations:");
            for x in &self.expectations {
                let _ = writeln!(s, "  {x}{}", line_of(&x.at));
            }
        }
        if !self.assertions.is_empty() {
            let _ = writeln!(s, "assertions:");
            for a in &self.assertions {
                let _ = writeln!(s, "  {a}{}", line_of(&a.at));
            }
        }
        if !self.campaign.is_empty() {
            let _ = writeln!(s, "campaign checks:");
            for c in &self.campaign {
                let _ = writeln!(s, "  {c}{}", line_of(&c.at));
            }
        }
        if let Some(sw) = &self.sweep {
            let names = sw.names();
            let _ = writeln!(s, "sweep: {} points over {}", sw.points.len(), names.join(", "));
            for p in &sw.points {
                let vals: Vec<String> = p.in_order(&names).map(|(k, v)| format!("{k} = {v}")).collect();
                let _ = writeln!(s, "  #{:<4} {}", p.index, vals.join(", "));
            }
        }
        s.trim_end().to_string()
    }
}
