//! Work shared between the runs of a plan (or of a server): the vehicle and controller
//! files resolved once per name, and the seed-free part of a run ([`Prepared`]: trim,
//! linear model, discretisation, nonlinear prediction) computed once per content key, so a
//! seed sweep flies one prediction whatever the number of its points.

use crate::run::{Prepared, RunSpec};
use model::Result;
use model::controller::Controller;
use model::vehicle::VehicleConfig;
use plan::Plan;
use std::collections::HashMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex, PoisonError};

/// One cache entry: filled by the first run that needs it while the others wait on its lock.
type Slot = Arc<Mutex<Option<Arc<Prepared>>>>;

/// Resolved files and prepared runs, shared by the worker threads of a plan or a server.
pub struct Shared {
    /// Content key → prepared run, most recently used last; at most `capacity` entries.
    prepared: Mutex<Vec<(String, Slot)>>,
    capacity: usize,
    /// Vehicle and controller files by name (None: resolved anew for every run).
    files: Option<Mutex<Files>>,
    computed: AtomicUsize,
}

#[derive(Default)]
struct Files {
    vehicles: HashMap<String, VehicleConfig>,
    controllers: HashMap<String, Controller>,
}

impl Shared {
    /// For the points of one plan: vehicle and controller names are read once (their files
    /// do not change during the plan), and up to `capacity` prepared runs are kept.
    pub fn for_plan(capacity: usize) -> Self {
        Self::new(capacity, true)
    }

    /// For a long-lived process (the server): files are read for every run (an upload may
    /// replace one), prepared runs are still shared by content, at most `capacity` kept.
    pub fn long_lived(capacity: usize) -> Self {
        Self::new(capacity, false)
    }

    fn new(capacity: usize, cache_files: bool) -> Self {
        Self {
            prepared: Mutex::new(Vec::new()),
            capacity: capacity.max(1),
            files: cache_files.then(|| Mutex::new(Files::default())),
            computed: AtomicUsize::new(0),
        }
    }

    /// How many runs were prepared (predictions flown) rather than found in the cache.
    pub fn predictions_computed(&self) -> usize {
        self.computed.load(Ordering::Relaxed)
    }

    /// Resolves one point of a plan like [`RunSpec::from_plan`], reading each vehicle and
    /// controller file once when the files are cached.
    pub fn resolve(&self, point: &Plan) -> Result<RunSpec> {
        let Some(files) = &self.files else { return RunSpec::from_plan(point) };
        let c = &point.config;
        let (vehicle, controller) = {
            let mut f = files.lock().unwrap_or_else(PoisonError::into_inner);
            let vehicle = match f.vehicles.get(&c.vehicle) {
                Some(v) => v.clone(),
                None => {
                    let v = VehicleConfig::load(&c.vehicle)?;
                    f.vehicles.insert(c.vehicle.clone(), v.clone());
                    v
                }
            };
            let controller = match f.controllers.get(&c.controller) {
                Some(k) => k.clone(),
                None => {
                    let k = Controller::load(&c.controller)?;
                    f.controllers.insert(c.controller.clone(), k.clone());
                    k
                }
            };
            (vehicle, controller)
        };
        RunSpec::from_parts(point, &vehicle, controller)
    }

    /// The seed-free part of `spec`'s run: from the cache when a run with the same content key
    /// was prepared, else computed here (concurrent runs with that key wait for it).
    pub fn prepared(&self, spec: &RunSpec) -> Result<Arc<Prepared>> {
        let key = spec.prepared_key();
        let slot = {
            let mut all = self.prepared.lock().unwrap_or_else(PoisonError::into_inner);
            let slot = match all.iter().position(|(k, _)| *k == key) {
                Some(i) => all.remove(i).1,
                None => Slot::default(),
            };
            all.push((key, slot.clone()));
            if all.len() > self.capacity {
                all.remove(0);
            }
            slot
        };
        let mut entry = slot.lock().unwrap_or_else(PoisonError::into_inner);
        if let Some(p) = entry.as_ref() {
            return Ok(p.clone());
        }
        let p = Arc::new(spec.prepare()?);
        self.computed.fetch_add(1, Ordering::Relaxed);
        *entry = Some(p.clone());
        Ok(p)
    }
}

impl std::fmt::Debug for Shared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shared")
            .field("capacity", &self.capacity)
            .field("predictions_computed", &self.predictions_computed())
            .finish_non_exhaustive()
    }
}

impl Default for Shared {
    /// A cache for one plan of at most 8 distinct prepared runs.
    fn default() -> Self {
        Self::for_plan(8)
    }
}
