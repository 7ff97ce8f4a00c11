//! The scenario compiler: a Rhai script runs once, in a sandbox, and yields a
//! [`Plan`] (design decision 1 (ARCHITECTURE.md)). Nothing here runs the simulation.
//!
//! The language is documented in `scenarios/README.md`; [`FUNCTIONS`] lists it.

mod api;
mod builder;
mod errors;
pub mod memory;
mod montecarlo;
mod order;
mod sandbox;
mod suggest;
mod values;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_memory;
#[cfg(test)]
mod tests_mistakes;
#[cfg(test)]
mod tests_params;
#[cfg(test)]
mod tests_warnings;
#[cfg(test)]
use tests as tests_support;

// The tests measure and enforce the compile's memory ceiling, as the `hssv` binary does.
#[cfg(test)]
#[global_allocator]
static ALLOCATOR: memory::Budgeted = memory::Budgeted;

pub use api::FUNCTIONS;
pub use errors::{Error, Result};
pub use montecarlo::{Dist, MonteCarloError, monte_carlo_points};
pub use sandbox::ScriptLimits;

use builder::{BuildCaps, PlanBuilder};
use errors::config_err;
use plan::{Plan, Sweep, Variant};
use serde_json::Value;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};

/// Native stack of the thread a script runs on: deep (but limited) script recursion
/// must never overflow it.
const SCRIPT_STACK_BYTES: usize = 64 * 1024 * 1024;
/// Most lines of `print` output kept from one script.
const MAX_LOG_LINES: usize = 1000;

/// How to compile: where `import` finds modules, and the sandbox's limits.
#[derive(Clone, Debug, Default)]
pub struct ScenarioOptions {
    /// The scenario library (`scenarios/lib`); `None`: found beside the script by
    /// [`compile_file`], and no imports at all for [`compile_str`].
    pub lib_dir: Option<PathBuf>,
    pub limits: ScriptLimits,
}

/// A compiled scenario: the plan, and what the script printed.
#[derive(Clone, Debug)]
pub struct Compiled {
    pub plan: Plan,
    pub log: Vec<String>,
}

/// Compiles a script's text; `name` becomes the plan's name.
pub fn compile_str(source: &str, name: &str, options: &ScenarioOptions) -> Result<Compiled> {
    let (source, name, options) = (source.to_string(), name.to_string(), options.clone());
    std::thread::Builder::new()
        .name("scenario".into())
        .stack_size(SCRIPT_STACK_BYTES)
        .spawn(move || {
            let counted = memory::track();
            let result = compile_here(&source, &name, &options);
            (result, counted.then(memory::peak))
        })
        .map_err(|e| config_err(format!("cannot start the scenario compiler: {e}")))?
        .join()
        .map(|(result, peak)| {
            memory::set_last_peak(peak);
            result
        })
        .unwrap_or_else(|_| Err(config_err("the scenario compiler failed unexpectedly (this is a bug)")))
}

/// Reads and compiles a scenario file; the plan is named after the file's stem and
/// imports come from the nearest `lib/` directory above it unless `options` names one.
pub fn compile_file(path: &Path, options: &ScenarioOptions) -> Result<Compiled> {
    let source = std::fs::read_to_string(path)
        .map_err(|source| model::Error::Io { path: path.display().to_string(), source })?;
    let name = path.file_stem().map_or("scenario".into(), |s| s.to_string_lossy().into_owned());
    let options = ScenarioOptions {
        lib_dir: options.lib_dir.clone().or_else(|| find_lib_dir(path)),
        ..options.clone()
    };
    compile_str(&source, &name, &options)
}

/// The scenario library for a script: `lib/` in the nearest directory above it that has one.
pub fn find_lib_dir(script: &Path) -> Option<PathBuf> {
    let start = script.canonicalize().ok()?;
    start.ancestors().skip(1).map(|d| d.join("lib")).find(|lib| lib.is_dir())
}

fn compile_here(source: &str, name: &str, options: &ScenarioOptions) -> Result<Compiled> {
    let limits = &options.limits;
    let caps = BuildCaps { max_events: limits.max_events, max_sweep_points: limits.max_sweep_points };
    let shared = Arc::new(Mutex::new(PlanBuilder::new(name, caps)));
    let sink = shared.clone();
    let log = move |line: String| {
        let mut b = sink.lock().unwrap_or_else(PoisonError::into_inner);
        if b.log.len() < MAX_LOG_LINES {
            b.log.push(line);
        }
    };
    // One engine for every evaluation: its wall-clock limit covers them all.
    let mut engine = sandbox::engine(limits, options.lib_dir.as_deref(), log);
    let orders = Arc::new(std::sync::OnceLock::new());
    api::register(&mut engine, &shared, &orders);
    // Parsed unoptimised first: the optimiser folds a constant map literal into a sorted map,
    // and the order its keys were written in is what a grid varies by.
    let level = engine.optimization_level();
    engine.set_optimization_level(rhai::OptimizationLevel::None);
    let parsed = engine.compile(source);
    engine.set_optimization_level(level);
    let parsed = parsed.map_err(|e| {
        let e: Box<rhai::EvalAltResult> = e.into();
        errors::translate(&e, limits, name)
    })?;
    let _ = orders.set(order::MapOrders::of(&parsed, api::ORDERED_MAP_CALLS));
    let ast = engine.optimize_ast(&rhai::Scope::new(), parsed, level);
    let evaluate =
        |bindings: BTreeMap<String, Value>, base: Option<plan::RunConfig>| -> Result<(Plan, Vec<String>)> {
            *shared.lock().unwrap_or_else(PoisonError::into_inner) =
                PlanBuilder::with_bindings(name, caps, bindings, base);
            engine.run_ast(&ast).map_err(|e| errors::translate(&e, limits, name))?;
            let builder = std::mem::replace(
                &mut *shared.lock().unwrap_or_else(PoisonError::into_inner),
                PlanBuilder::new(name, caps),
            );
            builder.finish().map_err(|(at, message)| match at {
                Some(at) => Error::Script { line: at.line, column: at.column, message },
                None => config_err(format!("scenario {name}: {message}")),
            })
        };
    let (mut plan, log) = evaluate(BTreeMap::new(), None)?;
    if plan.sweep.as_ref().is_some_and(Sweep::has_params) {
        let base = plan.config.clone();
        add_variants(&mut plan, limits.max_variants, |b| evaluate(b, Some(base.clone())).map(|(p, _)| p))?;
    }
    Ok(Compiled { plan, log })
}

/// The overrides a point's evaluation set differently from the plan's (a `set()` driven by
/// a parameter), or `None` when it changed anything else of the configuration or dropped
/// one of the plan's overrides.
fn variant_overrides(plan: &plan::RunConfig, point: &plan::RunConfig) -> Option<BTreeMap<String, Value>> {
    let bare = |c: &plan::RunConfig| plan::RunConfig { overrides: Default::default(), ..c.clone() };
    if bare(plan) != bare(point) || plan.overrides.keys().any(|k| !point.overrides.contains_key(k)) {
        return None;
    }
    Some(
        point
            .overrides
            .iter()
            .filter(|(k, v)| plan.overrides.get(*k) != Some(*v))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect(),
    )
}

/// Evaluates the script once for each distinct set of parameter values of the sweep and
/// keeps what each built (its timeline and checks) as the points' variants. A point's
/// evaluation must build the same sweep and configuration: parameters shape the test,
/// the settings are swept by name.
fn add_variants(
    plan: &mut Plan,
    max_variants: usize,
    mut evaluate: impl FnMut(BTreeMap<String, Value>) -> Result<Plan>,
) -> Result<()> {
    let Some(mut sweep) = plan.sweep.take() else { return Ok(()) };
    let mut sets: Vec<BTreeMap<String, Value>> = Vec::new();
    let mut index: HashMap<String, usize> = HashMap::new();
    for p in &mut sweep.points {
        let params = p.params();
        let key = serde_json::to_string(&params).unwrap_or_default();
        let i = *index.entry(key).or_insert_with(|| {
            sets.push(params);
            sets.len() - 1
        });
        p.variant = Some(i);
    }
    if sets.len() > max_variants {
        return Err(config_err(format!(
            "scenario {}: the sweep has {} distinct sets of parameters, more than the limit of {max_variants} \
             (the script is evaluated once for each)",
            plan.name,
            sets.len()
        )));
    }
    for set in sets {
        let shown = set.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(", ");
        let with = |e: Error| match e {
            Error::Script { line, column, message } => {
                Error::Script { line, column, message: format!("{message} (with {shown})") }
            }
            other => config_err(format!("{other} (with {shown})")),
        };
        let p = evaluate(set.clone()).map_err(with)?;
        let same_sweep = p.sweep.as_ref().is_some_and(|s| s.axes == sweep.axes && s.tables == sweep.tables);
        let overrides = variant_overrides(&plan.config, &p.config);
        let Some(overrides) = overrides.filter(|_| same_sweep) else {
            return Err(with(config_err(format!(
                "scenario {}: with parameters set, the script built another {}; parameters may shape the \
                 timeline, the checks and the values of set(…), not the sweep or the presets, backend, seed \
                 or speed (sweep those by name)",
                plan.name,
                if same_sweep { "configuration" } else { "sweep" }
            ))));
        };
        sweep.variants.push(Variant {
            timeline: p.timeline,
            expectations: p.expectations,
            assertions: p.assertions,
            overrides,
        });
    }
    plan.sweep = Some(sweep);
    Ok(())
}
