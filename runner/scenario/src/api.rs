//! The functions a scenario script calls, registered on the engine. Each checks its
//! arguments and records into the shared [`PlanBuilder`]; errors carry the call's place.

use crate::builder::PlanBuilder;
use crate::values::{array, map, num, string, to_json};
use plan::{Comparison, Loc, Scope, SurfaceName, Window};
use rhai::{Dynamic, Engine, EvalAltResult, FLOAT, NativeCallContext};
use std::path::Path;
use std::sync::{Arc, Mutex, PoisonError};

/// The builder shared by every registered function of one compilation.
pub(crate) type Shared = Arc<Mutex<PlanBuilder>>;

/// The order the script wrote its map literals' keys in, set once it is parsed.
pub(crate) type Orders = Arc<std::sync::OnceLock<crate::order::MapOrders>>;

/// The calls whose map's keys keep the order the script wrote them in.
pub(crate) const ORDERED_MAP_CALLS: &[&str] = &["sweep_grid", "sweep_zip"];

/// Every function of the language: name, how it is called, what it does (kept in step
/// with `scenarios/README.md` by a test, and used to explain a wrong call).
pub const FUNCTIONS: &[(&str, &str, &str)] = &[
    ("deg", "deg(degrees)", "degrees to radians"),
    ("to_deg", "to_deg(radians)", "radians to degrees"),
    ("describe", "describe(text)", "a one-line description of the scenario"),
    ("vehicle", "vehicle(name_or_path)", "vehicle preset or TOML file"),
    ("controller", "controller(name_or_path)", "controller preset or JSON file"),
    ("backend", "backend(name)", "\"sim\", \"nonlinear\" or \"rig\""),
    ("requires", "requires(backend)", "the backend the scenario is for: refused on any other"),
    ("trim_mode", "trim_mode(mode)", "\"supported\" (default) or \"free\""),
    ("tunnel_speed", "tunnel_speed(m_per_s)", "tunnel speed, replaces the vehicle's speed"),
    ("seed", "seed(n)", "seed of the run's random generators"),
    ("record_rate", "record_rate(hz)", "telemetry recording rate"),
    ("record", "record(policy)", "which runs keep a recording: \"all\", \"failures\" or \"none\""),
    ("set", "set(name, value)", "override one setting by dotted name"),
    (
        "scale",
        "scale(name, factor)",
        "override one setting by dotted name relative to its nominal value: × factor",
    ),
    ("settle", "settle(seconds)", "let the loop settle: advance the clock"),
    ("hold", "hold(seconds)", "keep everything as it is: advance the clock"),
    ("pitch_to", "pitch_to(radians)", "step the pitch reference"),
    ("step_to", "step_to(radians)", "the same as pitch_to"),
    ("ramp_to", "ramp_to(radians, seconds)", "ramp the pitch reference; advances the clock"),
    ("gust_on", "gust_on(freq_hz)", "gust generator on, backend's default amplitude"),
    ("gust_on", "gust_on(freq_hz, amplitude_radians)", "gust generator on"),
    (
        "gust_on",
        "gust_on(freq_hz, amplitude_radians, phase_radians)",
        "gust generator on, its sine starting at a phase",
    ),
    ("gust_off", "gust_off()", "gust generator off"),
    ("fin_offset", "fin_offset(radians)", "constant fin deflection offset from now on"),
    ("segment", "segment(label)", "start a named segment"),
    ("open_loop", "open_loop()", "no controller: the surfaces follow the commands below (static vehicle)"),
    ("cav_to", "cav_to(radians)", "open loop: cavitator command (relative to trim)"),
    ("fin_to", "fin_to(radians)", "open loop: fin command (relative to trim)"),
    (
        "cav_sine",
        "cav_sine(amplitude_radians, freq_hz, cycles)",
        "open loop: cavitator sine; advances the clock",
    ),
    ("fin_sine", "fin_sine(amplitude_radians, freq_hz, cycles)", "open loop: fin sine; advances the clock"),
    (
        "cav_staircase",
        "cav_staircase(from_radians, to_radians, levels, hold_s)",
        "open loop: equal cavitator steps, each held; advances the clock",
    ),
    (
        "fin_staircase",
        "fin_staircase(from_radians, to_radians, levels, hold_s)",
        "open loop: equal fin steps, each held; advances the clock",
    ),
    ("now", "now()", "the scenario clock, s"),
    ("theta_ref", "theta_ref()", "the current pitch reference, rad"),
    ("expect", "expect(metric, op, bound)", "a metric of the whole run"),
    ("expect_in", "expect_in(segment, metric, op, bound)", "a metric of one segment"),
    ("expect_near", "expect_near(metric, value, tolerance)", "metric within ± tolerance"),
    ("expect_near", "expect_near(metric, value, tolerance, \"%\")", "metric within ± tolerance %"),
    ("expect_near_in", "expect_near_in(segment, metric, value, tolerance)", "the same, in one segment"),
    ("expect_near_in", "expect_near_in(segment, metric, value, tolerance, \"%\")", "the same, in %"),
    (
        "expect_step",
        "expect_step(index, metric, op, bound)",
        "a per-step metric of one pitch step (0 is the first)",
    ),
    ("report", "report(metric)", "record a metric of the whole run with no bound: shown and stored"),
    ("report_in", "report_in(segment, metric)", "the same, of one segment"),
    ("report_step", "report_step(index, metric)", "the same, of one pitch step"),
    (
        "settling_band",
        "settling_band(#{ pct: percent, abs: radians })",
        "the band a step settles into: pct of the step, abs, or the larger of both",
    ),
    (
        "envelope",
        "envelope(#{ pitch_deg: 20.0, reason: \"why\" })",
        "tighten the built-in envelope; a limit wider than its default needs a reason",
    ),
    (
        "expect_campaign",
        "expect_campaign(metric, stat, op, bound)",
        "a statistic (worst, max, min, mean, std, p5, p50, p95) of a metric over a campaign's runs",
    ),
    (
        "expect_pass_fraction",
        "expect_pass_fraction(fraction, confidence)",
        "at least this fraction of a campaign's runs pass, with this confidence",
    ),
    (
        "expect_trend",
        "expect_trend(metric, direction, swept_name)",
        "a metric moves one way (increasing, decreasing, non_increasing, non_decreasing) as a swept value increases",
    ),
    (
        "expect_vs_point",
        "expect_vs_point(point, metric, op, reference_point)",
        "a point's metric (\"each\": every other point's) compares with a reference point's",
    ),
    (
        "settles_within",
        "settles_within(after_s, tolerance_radians)",
        "|θ_ref − θ| < tol from after_s after each step",
    ),
    ("always", "always(signal, op, bound)", "a signal bound over the whole run"),
    ("always_in", "always_in(segment, signal, op, bound)", "a signal bound over a segment"),
    (
        "always_in",
        "always_in(segment, after_s, signal, op, bound)",
        "the same, from after_s into the segment",
    ),
    ("between", "between(from_s, to_s, signal, op, bound)", "a signal bound over a time window"),
    (
        "after_each_step",
        "after_each_step(after_s, signal, op, bound)",
        "a bound from after_s after each step to its end",
    ),
    (
        "after_each_step",
        "after_each_step(after_s, for_s, signal, op, bound)",
        "a bound for for_s from after_s after each step",
    ),
    ("param", "param(name, default)", "a script parameter: its value at this sweep point, or the default"),
    ("sweep", "sweep(name, values)", "run once per value (a setting or a parameter)"),
    ("sweep_grid", "sweep_grid(map)", "run once per combination of the map's lists"),
    ("sweep_zip", "sweep_zip(map)", "run once per position of the map's equally long lists (paired)"),
    (
        "monte_carlo",
        "monte_carlo(n, map)",
        "run n samples of the map's distributions, each with its own seed",
    ),
    ("uniform", "uniform(lo, hi)", "Monte Carlo: uniform on [lo, hi]"),
    ("normal", "normal(mean, sd)", "Monte Carlo: normal, truncated to mean ± 3 sd"),
    ("uniform_rel", "uniform_rel(r)", "Monte Carlo: the nominal value × (1 ± r), uniform"),
    ("normal_rel", "normal_rel(sd)", "Monte Carlo: the nominal value × (1 + N(0, sd)), truncated to ± 3 sd"),
];

/// Where the current call is in the script (or in a library module).
fn loc(ctx: &NativeCallContext) -> Loc {
    let p = ctx.call_position();
    let module = ctx
        .call_source()
        .filter(|s| !s.is_empty())
        .map(|s| Path::new(s).file_stem().map_or(s.to_string(), |f| f.to_string_lossy().into_owned()));
    Loc { line: p.line().unwrap_or(0), column: p.position().unwrap_or(0), module }
}

/// Runs `f` on the builder; a failure becomes a runtime error naming the function.
fn with<T>(
    b: &Shared,
    ctx: &NativeCallContext,
    f: impl FnOnce(&mut PlanBuilder, Loc) -> Result<T, String>,
) -> Result<T, Box<EvalAltResult>> {
    let at = loc(ctx);
    let mut guard = b.lock().unwrap_or_else(PoisonError::into_inner);
    guard.config_call(ctx.fn_name(), &at);
    f(&mut guard, at).map_err(|m| fail(ctx, m))
}

fn fail(ctx: &NativeCallContext, m: String) -> Box<EvalAltResult> {
    Box::new(EvalAltResult::ErrorRuntime(format!("{}: {m}", ctx.fn_name()).into(), ctx.call_position()))
}

type R<T = ()> = Result<T, Box<EvalAltResult>>;

/// Registers every function of [`FUNCTIONS`] on `engine`, recording into `b`.
pub(crate) fn register(engine: &mut Engine, b: &Shared, orders: &Orders) {
    engine.register_fn("deg", |ctx: NativeCallContext, x: Dynamic| -> R<FLOAT> {
        num(&x, "the angle").map(f64::to_radians).map_err(|m| fail(&ctx, m))
    });
    engine.register_fn("to_deg", |ctx: NativeCallContext, x: Dynamic| -> R<FLOAT> {
        num(&x, "the angle").map(f64::to_degrees).map_err(|m| fail(&ctx, m))
    });
    register_config(engine, b);
    register_timeline(engine, b);
    register_expect(engine, b);
    register_assert(engine, b);
    register_sweep(engine, b, orders);
}

fn register_config(engine: &mut Engine, b: &Shared) {
    let s = b.clone();
    engine.register_fn("describe", move |ctx: NativeCallContext, t: Dynamic| -> R {
        with(&s, &ctx, |p, _| {
            p.describe(string(&t, "the description")?);
            Ok(())
        })
    });
    let s = b.clone();
    engine.register_fn("vehicle", move |ctx: NativeCallContext, n: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.vehicle(string(&n, "the vehicle")?))
    });
    let s = b.clone();
    engine.register_fn("controller", move |ctx: NativeCallContext, n: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.controller(string(&n, "the controller")?))
    });
    let s = b.clone();
    engine.register_fn("backend", move |ctx: NativeCallContext, n: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.backend(&string(&n, "the backend")?))
    });
    let s = b.clone();
    engine.register_fn("requires", move |ctx: NativeCallContext, n: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.requires(&string(&n, "the backend")?, at))
    });
    let s = b.clone();
    engine.register_fn("trim_mode", move |ctx: NativeCallContext, n: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.trim(&string(&n, "the trim mode")?))
    });
    let s = b.clone();
    engine.register_fn("tunnel_speed", move |ctx: NativeCallContext, v: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.tunnel_speed(num(&v, "the tunnel speed")?, at))
    });
    let s = b.clone();
    engine.register_fn("seed", move |ctx: NativeCallContext, v: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.seed(num(&v, "the seed")?))
    });
    let s = b.clone();
    engine.register_fn("record_rate", move |ctx: NativeCallContext, v: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.record_rate(num(&v, "the recording rate")?))
    });
    let s = b.clone();
    engine.register_fn("record", move |ctx: NativeCallContext, n: Dynamic| -> R {
        with(&s, &ctx, |p, _| p.record(&string(&n, "the recording policy")?))
    });
    let s = b.clone();
    engine.register_fn("scale", move |ctx: NativeCallContext, n: Dynamic, f: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let name = string(&n, "the setting's name")?;
            let factor = num(&f, &format!("the factor of {name}"))?;
            if factor <= 0.0 {
                return Err(format!(
                    "the factor of {name} must be > 0 (1.0 is the nominal value), got {factor}"
                ));
            }
            p.set(name, plan::scaled(factor), at)
        })
    });
    let s = b.clone();
    engine.register_fn("set", move |ctx: NativeCallContext, n: Dynamic, v: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let name = string(&n, "the setting's name")?;
            let value = to_json(&v, &format!("the value of {name}"))?;
            p.set(name, value, at)
        })
    });
}

fn register_timeline(engine: &mut Engine, b: &Shared) {
    for name in ["hold", "settle"] {
        let s = b.clone();
        engine.register_fn(name, move |ctx: NativeCallContext, t: Dynamic| -> R {
            with(&s, &ctx, |p, at| p.hold_at(num(&t, "the time")?, at))
        });
    }
    for name in ["pitch_to", "step_to"] {
        let s = b.clone();
        engine.register_fn(name, move |ctx: NativeCallContext, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| p.pitch_to(num(&x, "the pitch reference")?, at))
        });
    }
    let s = b.clone();
    engine.register_fn("ramp_to", move |ctx: NativeCallContext, x: Dynamic, t: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.ramp_to(num(&x, "the pitch reference")?, num(&t, "the ramp duration")?, at))
    });
    let s = b.clone();
    engine.register_fn("gust_on", move |ctx: NativeCallContext, f: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.gust_on(num(&f, "the gust frequency")?, None, 0.0, at))
    });
    let s = b.clone();
    engine.register_fn("gust_on", move |ctx: NativeCallContext, f: Dynamic, a: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            p.gust_on(num(&f, "the gust frequency")?, Some(num(&a, "the gust amplitude")?), 0.0, at)
        })
    });
    let s = b.clone();
    engine.register_fn("gust_on", move |ctx: NativeCallContext, f: Dynamic, a: Dynamic, ph: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let (f, a) = (num(&f, "the gust frequency")?, num(&a, "the gust amplitude")?);
            p.gust_on(f, Some(a), num(&ph, "the gust phase")?, at)
        })
    });
    let s = b.clone();
    engine.register_fn("gust_off", move |ctx: NativeCallContext| -> R {
        with(&s, &ctx, |p, at| p.gust_off(at))
    });
    let s = b.clone();
    engine.register_fn("fin_offset", move |ctx: NativeCallContext, x: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.fin_offset(num(&x, "the fin offset")?, at))
    });
    let s = b.clone();
    engine.register_fn("segment", move |ctx: NativeCallContext, l: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.segment(string(&l, "the segment label")?, at))
    });
    register_open_loop(engine, b);
    let s = b.clone();
    engine
        .register_fn("now", move |ctx: NativeCallContext| -> R<FLOAT> { with(&s, &ctx, |p, _| Ok(p.now())) });
    let s = b.clone();
    engine.register_fn("theta_ref", move |ctx: NativeCallContext| -> R<FLOAT> {
        with(&s, &ctx, |p, _| Ok(p.theta_ref()))
    });
}

fn register_open_loop(engine: &mut Engine, b: &Shared) {
    let s = b.clone();
    engine.register_fn("open_loop", move |ctx: NativeCallContext| -> R {
        with(&s, &ctx, |p, _| p.open_loop())
    });
    for (surface, name) in [(SurfaceName::Cav, "cav"), (SurfaceName::Fin, "fin")] {
        let s = b.clone();
        engine.register_fn(format!("{name}_to"), move |ctx: NativeCallContext, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| p.surface_to(surface, num(&x, "the deflection")?, at))
        });
        let s = b.clone();
        engine.register_fn(
            format!("{name}_sine"),
            move |ctx: NativeCallContext, a: Dynamic, f: Dynamic, n: Dynamic| -> R {
                with(&s, &ctx, |p, at| {
                    let (a, f) = (num(&a, "the amplitude")?, num(&f, "the frequency")?);
                    p.surface_sine(surface, a, f, num(&n, "the number of cycles")?, at)
                })
            },
        );
        let s = b.clone();
        engine.register_fn(
            format!("{name}_staircase"),
            move |ctx: NativeCallContext, from: Dynamic, to: Dynamic, n: Dynamic, h: Dynamic| -> R {
                with(&s, &ctx, |p, at| {
                    let (from, to) = (num(&from, "the first level")?, num(&to, "the last level")?);
                    let (n, h) = (num(&n, "the number of levels")?, num(&h, "the hold time")?);
                    p.surface_staircase(surface, from, to, n, h, at)
                })
            },
        );
    }
}

fn register_expect(engine: &mut Engine, b: &Shared) {
    let s = b.clone();
    engine.register_fn("expect", move |ctx: NativeCallContext, m: Dynamic, op: Dynamic, x: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let c = Comparison::parse(&string(&op, "the comparison")?, num(&x, "the bound")?)?;
            p.expect(None, string(&m, "the metric")?, c, at)
        })
    });
    let s = b.clone();
    engine.register_fn(
        "expect_in",
        move |ctx: NativeCallContext, seg: Dynamic, m: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let c = Comparison::parse(&string(&op, "the comparison")?, num(&x, "the bound")?)?;
                p.expect(Some(string(&seg, "the segment")?), string(&m, "the metric")?, c, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "expect_step",
        move |ctx: NativeCallContext, i: Dynamic, m: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let i = PlanBuilder::step_index(num(&i, "the step index")?)?;
                let c = Comparison::parse(&string(&op, "the comparison")?, num(&x, "the bound")?)?;
                p.expect_scoped(Scope::Step(i), string(&m, "the metric")?, c, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn("report", move |ctx: NativeCallContext, m: Dynamic| -> R {
        with(&s, &ctx, |p, at| p.expect_scoped(Scope::Run, string(&m, "the metric")?, Comparison::Report, at))
    });
    let s = b.clone();
    engine.register_fn("report_in", move |ctx: NativeCallContext, g: Dynamic, m: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let scope = Scope::Segment(string(&g, "the segment")?);
            p.expect_scoped(scope, string(&m, "the metric")?, Comparison::Report, at)
        })
    });
    let s = b.clone();
    engine.register_fn("report_step", move |ctx: NativeCallContext, i: Dynamic, m: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let scope = Scope::Step(PlanBuilder::step_index(num(&i, "the step index")?)?);
            p.expect_scoped(scope, string(&m, "the metric")?, Comparison::Report, at)
        })
    });
    let s = b.clone();
    engine.register_fn("settling_band", move |ctx: NativeCallContext, m: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let m = map(&m, "the settling band")?;
            let (mut pct, mut abs) = (None, None);
            for (k, v) in &m {
                match k.as_str() {
                    "pct" => pct = Some(num(v, "the settling band's pct")?),
                    "abs" => abs = Some(num(v, "the settling band's abs")?),
                    other => {
                        let hint = crate::suggest::did_you_mean(other, &["pct", "abs"])
                            .map_or(String::new(), |s| format!(" (did you mean '{s}'?)"));
                        return Err(format!(
                            "the settling band has no '{other}'{hint}: give pct (percent of the step), abs (radians) or both"
                        ));
                    }
                }
            }
            p.settling_band(pct, abs, at)
        })
    });
    let s = b.clone();
    engine.register_fn("envelope", move |ctx: NativeCallContext, m: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let mut change = plan::EnvelopeChange { at: Some(at), ..plan::EnvelopeChange::default() };
            for (k, v) in &map(&m, "the envelope")? {
                match k.as_str() {
                    "reason" => change.reason = Some(string(v, "the envelope's reason")?),
                    name => {
                        let value = num(v, &format!("the envelope's {name}"))?;
                        change.limits.insert(name.to_string(), value);
                    }
                }
            }
            p.envelope(change)
        })
    });
    let s = b.clone();
    engine.register_fn(
        "expect_campaign",
        move |ctx: NativeCallContext, m: Dynamic, st: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let stat = plan::CampaignStat::parse(&string(&st, "the statistic")?)?;
                let comparison = Comparison::parse(&string(&op, "the comparison")?, num(&x, "the bound")?)?;
                let metric = string(&m, "the metric")?;
                p.expect_campaign(plan::CampaignJudge::Metric { metric, stat, comparison }, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "expect_trend",
        move |ctx: NativeCallContext, m: Dynamic, d: Dynamic, n: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let metric = string(&m, "the metric")?;
                let direction = plan::TrendDirection::parse(&string(&d, "the trend")?)?;
                let along = string(&n, "the swept name")?;
                p.expect_campaign(plan::CampaignJudge::Trend { metric, direction, along }, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "expect_vs_point",
        move |ctx: NativeCallContext, i: Dynamic, m: Dynamic, op: Dynamic, r: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let point = if i.is_string() {
                    match string(&i, "the point")?.as_str() {
                        "each" => None,
                        other => return Err(format!("the point is an index or \"each\", got \"{other}\"")),
                    }
                } else {
                    Some(PlanBuilder::point_index(num(&i, "the point")?)?)
                };
                let reference = PlanBuilder::point_index(num(&r, "the reference point")?)?;
                let op = plan::BoundOp::parse(&string(&op, "the comparison")?)?;
                let metric = string(&m, "the metric")?;
                p.expect_campaign(plan::CampaignJudge::VsPoint { metric, point, op, reference }, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn("expect_pass_fraction", move |ctx: NativeCallContext, f: Dynamic, c: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let fraction = num(&f, "the pass fraction")?;
            let confidence = num(&c, "the confidence")?;
            p.expect_campaign(plan::CampaignJudge::PassFraction { fraction, confidence }, at)
        })
    });
    let near = |seg: Option<&Dynamic>, m: &Dynamic, v: &Dynamic, t: &Dynamic, u: Option<&Dynamic>| {
        let seg = seg.map(|d| string(d, "the segment")).transpose()?;
        let unit = u.map(|d| string(d, "the tolerance unit")).transpose()?.unwrap_or_default();
        let c = PlanBuilder::near(num(v, "the expected value")?, num(t, "the tolerance")?, &unit)?;
        Ok::<_, String>((seg, string(m, "the metric")?, c))
    };
    let s = b.clone();
    engine.register_fn(
        "expect_near",
        move |ctx: NativeCallContext, m: Dynamic, v: Dynamic, t: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let (seg, m, c) = near(None, &m, &v, &t, None)?;
                p.expect(seg, m, c, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "expect_near",
        move |ctx: NativeCallContext, m: Dynamic, v: Dynamic, t: Dynamic, u: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let (seg, m, c) = near(None, &m, &v, &t, Some(&u))?;
                p.expect(seg, m, c, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "expect_near_in",
        move |ctx: NativeCallContext, g: Dynamic, m: Dynamic, v: Dynamic, t: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let (seg, m, c) = near(Some(&g), &m, &v, &t, None)?;
                p.expect(seg, m, c, at)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "expect_near_in",
        move |ctx: NativeCallContext, g: Dynamic, m: Dynamic, v: Dynamic, t: Dynamic, u: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let (seg, m, c) = near(Some(&g), &m, &v, &t, Some(&u))?;
                p.expect(seg, m, c, at)
            })
        },
    );
}

/// Reads `signal, op, bound` and records an assertion over `window`.
fn assertion(
    p: &mut PlanBuilder,
    at: Loc,
    w: Window,
    sig: &Dynamic,
    op: &Dynamic,
    x: &Dynamic,
) -> Result<(), String> {
    p.assert(&string(sig, "the signal")?, &string(op, "the operator")?, num(x, "the bound")?, w, at)
}

fn register_assert(engine: &mut Engine, b: &Shared) {
    let s = b.clone();
    engine.register_fn("settles_within", move |ctx: NativeCallContext, a: Dynamic, tol: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let w = Window::EachStep { after_s: num(&a, "the time after each step")?, for_s: None };
            p.assert("theta_err", "abs<", num(&tol, "the tolerance")?, w, at)
        })
    });
    let s = b.clone();
    engine.register_fn("always", move |ctx: NativeCallContext, sig: Dynamic, op: Dynamic, x: Dynamic| -> R {
        with(&s, &ctx, |p, at| assertion(p, at, Window::Run, &sig, &op, &x))
    });
    let s = b.clone();
    engine.register_fn(
        "always_in",
        move |ctx: NativeCallContext, g: Dynamic, sig: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let w = Window::Segment { label: string(&g, "the segment")?, after_s: 0.0 };
                assertion(p, at, w, &sig, &op, &x)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "always_in",
        move |ctx: NativeCallContext, g: Dynamic, a: Dynamic, sig: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let w = Window::Segment { label: string(&g, "the segment")?, after_s: num(&a, "the delay")? };
                assertion(p, at, w, &sig, &op, &x)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "between",
        move |ctx: NativeCallContext, f: Dynamic, t: Dynamic, sig: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let w = Window::Between {
                    from_s: num(&f, "the window start")?,
                    to_s: num(&t, "the window end")?,
                };
                assertion(p, at, w, &sig, &op, &x)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "after_each_step",
        move |ctx: NativeCallContext, a: Dynamic, sig: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let w = Window::EachStep { after_s: num(&a, "the time after each step")?, for_s: None };
                assertion(p, at, w, &sig, &op, &x)
            })
        },
    );
    let s = b.clone();
    engine.register_fn(
        "after_each_step",
        move |ctx: NativeCallContext, a: Dynamic, d: Dynamic, sig: Dynamic, op: Dynamic, x: Dynamic| -> R {
            with(&s, &ctx, |p, at| {
                let w = Window::EachStep {
                    after_s: num(&a, "the time after each step")?,
                    for_s: Some(num(&d, "the window length")?),
                };
                assertion(p, at, w, &sig, &op, &x)
            })
        },
    );
}

/// A distribution as a script value: a map with its kind and parameters.
fn dist_map(kind: &str, fields: &[(&str, f64)]) -> rhai::Map {
    let mut m = rhai::Map::new();
    m.insert("dist".into(), Dynamic::from(kind.to_string()));
    for (k, v) in fields {
        m.insert((*k).into(), Dynamic::from_float(*v));
    }
    m
}

/// Reads a distribution map back (made by `uniform`, `normal`, … above).
fn dist_of(d: &Dynamic, name: &str) -> Result<crate::montecarlo::Dist, String> {
    let what = format!("the distribution of '{name}'");
    let m = map(d, &what).map_err(|_| {
        format!("{what} must be made by uniform(lo, hi), normal(mean, sd), uniform_rel(r) or normal_rel(sd)")
    })?;
    let kind = m.get("dist").map(|k| k.to_string()).ok_or_else(|| format!("{what} has no 'dist'"))?;
    let mut fields = std::collections::BTreeMap::new();
    for (k, v) in &m {
        if k.as_str() != "dist" {
            fields.insert(k.to_string(), num(v, &format!("{what}: {k}"))?);
        }
    }
    crate::montecarlo::Dist::from_map(&fields, &kind)
}

/// The entries of a map argument in the order the script wrote them; a map built elsewhere
/// (a library, or keys written in two orders) keeps Rhai's alphabetical order and says so.
fn written_order<'m>(
    orders: &Orders,
    ctx: &NativeCallContext,
    m: &'m rhai::Map,
    b: &Shared,
) -> Vec<(&'m str, &'m Dynamic)> {
    let at = loc(ctx);
    let call = (at.module.is_none()).then_some((at.line, at.column));
    let order = orders.get().and_then(|o| o.order(call, m.keys().map(|k| k.as_str())));
    match order {
        Some(names) => {
            names.iter().filter_map(|n| m.get_key_value(n.as_str())).map(|(k, v)| (k.as_str(), v)).collect()
        }
        None => {
            if m.len() > 1 {
                let mut guard = b.lock().unwrap_or_else(PoisonError::into_inner);
                guard.warn(
                    &at,
                    format!(
                        "{}: the map's order is not known here (it was not written in this call), so its \
                         names go in alphabetical order, the first varying slowest; write the map in the call, \
                         or give one sweep(name, values) per name",
                        ctx.fn_name()
                    ),
                );
            }
            m.iter().map(|(k, v)| (k.as_str(), v)).collect()
        }
    }
}

fn register_sweep(engine: &mut Engine, b: &Shared, orders: &Orders) {
    let s = b.clone();
    engine.register_fn("param", move |ctx: NativeCallContext, n: Dynamic, d: Dynamic| -> R<Dynamic> {
        let v = with(&s, &ctx, |p, at| {
            let name = string(&n, "the parameter's name")?;
            let default = to_json(&d, "the parameter's default")?;
            p.param(name, default, at)
        })?;
        Ok(crate::values::from_json(&v))
    });
    let (s, o) = (b.clone(), orders.clone());
    engine.register_fn("sweep_zip", move |ctx: NativeCallContext, m: Dynamic| -> R {
        let m = map(&m, "the paired sweep").map_err(|e| fail(&ctx, e))?;
        let entries = written_order(&o, &ctx, &m, &s);
        with(&s, &ctx, |p, at| {
            let mut lists = Vec::new();
            for (name, vs) in entries {
                let what = format!("the values of '{name}'");
                let values = array(vs, &what, p.max_points())?
                    .iter()
                    .map(|v| to_json(v, &what))
                    .collect::<Result<Vec<_>, _>>()?;
                lists.push((name.to_string(), values));
            }
            p.sweep_zip(lists, at)
        })
    });
    let s = b.clone();
    engine.register_fn("monte_carlo", move |ctx: NativeCallContext, n: Dynamic, m: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let count = num(&n, "the number of samples")?;
            let m = map(&m, "the Monte Carlo settings")?;
            let dists = m
                .iter()
                .map(|(k, d)| dist_of(d, k).map(|d| (k.to_string(), d)))
                .collect::<Result<Vec<_>, _>>()?;
            p.monte_carlo(count, dists, at)
        })
    });
    engine.register_fn("uniform", |ctx: NativeCallContext, lo: Dynamic, hi: Dynamic| -> R<rhai::Map> {
        let lo = num(&lo, "lo").map_err(|m| fail(&ctx, m))?;
        let hi = num(&hi, "hi").map_err(|m| fail(&ctx, m))?;
        crate::montecarlo::Dist::Uniform { lo, hi }.check().map_err(|m| fail(&ctx, m))?;
        Ok(dist_map("uniform", &[("lo", lo), ("hi", hi)]))
    });
    engine.register_fn("normal", |ctx: NativeCallContext, mean: Dynamic, sd: Dynamic| -> R<rhai::Map> {
        let mean = num(&mean, "the mean").map_err(|m| fail(&ctx, m))?;
        let sd = num(&sd, "the standard deviation").map_err(|m| fail(&ctx, m))?;
        crate::montecarlo::Dist::Normal { mean, sd }.check().map_err(|m| fail(&ctx, m))?;
        Ok(dist_map("normal", &[("mean", mean), ("sd", sd)]))
    });
    engine.register_fn("uniform_rel", |ctx: NativeCallContext, r: Dynamic| -> R<rhai::Map> {
        let r = num(&r, "the relative range").map_err(|m| fail(&ctx, m))?;
        crate::montecarlo::Dist::UniformRel { r }.check().map_err(|m| fail(&ctx, m))?;
        Ok(dist_map("uniform_rel", &[("r", r)]))
    });
    engine.register_fn("normal_rel", |ctx: NativeCallContext, sd: Dynamic| -> R<rhai::Map> {
        let sd = num(&sd, "the relative standard deviation").map_err(|m| fail(&ctx, m))?;
        crate::montecarlo::Dist::NormalRel { sd }.check().map_err(|m| fail(&ctx, m))?;
        Ok(dist_map("normal_rel", &[("sd", sd)]))
    });
    let s = b.clone();
    engine.register_fn("sweep", move |ctx: NativeCallContext, n: Dynamic, vs: Dynamic| -> R {
        with(&s, &ctx, |p, at| {
            let name = string(&n, "the swept name")?;
            let what = format!("the values of {name}");
            let values = array(&vs, &what, p.max_points())?
                .iter()
                .map(|v| to_json(v, &what))
                .collect::<Result<_, _>>()?;
            p.sweep(name, values, at)
        })
    });
    let (s, o) = (b.clone(), orders.clone());
    engine.register_fn("sweep_grid", move |ctx: NativeCallContext, m: Dynamic| -> R {
        let m = map(&m, "the sweep grid").map_err(|e| fail(&ctx, e))?;
        let entries = written_order(&o, &ctx, &m, &s);
        with(&s, &ctx, |p, at| {
            if entries.is_empty() {
                return Err("the sweep grid is empty".into());
            }
            for (name, vs) in entries {
                let what = format!("the values of {name}");
                let values = array(vs, &what, p.max_points())?
                    .iter()
                    .map(|v| to_json(v, &what))
                    .collect::<Result<_, _>>()?;
                p.sweep(name.to_string(), values, at.clone())?;
            }
            Ok(())
        })
    });
}
