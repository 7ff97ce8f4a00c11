//! `hssv regress --server URL`: the suite's cases run on a server instead of here. Each
//! job is submitted over the REST API as a run of its compiled plan, waited for, and read
//! back (the run's JSON and its MCAP recording) into the `Executed` a local run gives;
//! the caller judges them with the same `regress::judge` and, when done, stores
//! the judged suite on the server (`POST /api/v1/suites` with trigger `cli`).

use super::{SuiteError, case_request, executed};
use crate::client::{Client, Reply};
use api::{CliTrigger, JudgedSuite, RunDetails, Submitted, SuiteStored};
use campaign::RunResult;
use regress::{Executed, Job, JobKey, Suite, Trace, finish};
use sim::verdict::Verdict;
use std::collections::HashMap;
use std::time::Duration;

/// How often pending runs are looked at.
const POLL: Duration = Duration::from_millis(50);

/// A job the server would not run: an error result naming why.
pub fn refused(job: &Job, message: String) -> Executed {
    let c = &job.plan.config;
    let point = job.plan.point.as_ref();
    let result = RunResult {
        index: point.map_or(0, |p| p.index),
        params: point.map(|p| p.values.clone()).unwrap_or_default(),
        verdict: Verdict::Error,
        metrics: Default::default(),
        steps: Vec::new(),
        checks: Vec::new(),
        artifact: None,
        csv: None,
        error: Some(message),
        error_class: None,
        abort_reason: None,
        seed: c.seed,
        backend: c.backend.name().into(),
        vehicle: c.vehicle.clone(),
        controller: c.controller.clone(),
        controller_hash: String::new(),
        conditions: None,
    };
    finish(job, result, Trace::default())
}

fn ok(r: Reply, what: &str) -> Result<Reply, SuiteError> {
    if (200..300).contains(&r.status) {
        Ok(r)
    } else {
        Err(SuiteError::Refused { what: what.to_string(), problem: r.problem() })
    }
}

/// Runs every job on the server at `client`; `progress(done, total)` as runs end. Returns
/// the executed jobs and each job's run id. Fails only when the server cannot be talked to.
/// With `controller` (NAME@VERSION or a hash) every case flies that controller version.
pub async fn obtain(
    client: &Client,
    suite: &Suite,
    jobs: &[Job],
    progress: &(dyn Fn(usize, usize) + Sync),
    flown: Flown<'_>,
) -> Result<(Vec<Executed>, HashMap<JobKey, i64>), SuiteError> {
    let Flown { controller, vehicle } = flown;
    let mut out = Vec::new();
    let mut run_of = HashMap::new();
    let tmp = std::env::temp_dir().join(format!("hssv-regress-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)
        .map_err(|source| SuiteError::Io { what: tmp.display().to_string(), source })?;
    // Every prediction of a case (linear and nonlinear) is computed with the controller that flew.
    let flown = match controller {
        Some(c) => Some(local_controller(client, c, &tmp).await?),
        None => None,
    };
    let flown_vehicle = match vehicle {
        Some(v) => Some(local_vehicle(client, v, &tmp).await?),
        None => None,
    };
    for job in jobs {
        let req = match case_request(suite, job) {
            Ok(r) => r,
            Err(e) => {
                out.push(refused(job, e.to_string()));
                continue;
            }
        };
        let mut req = req;
        if let (Some(c), Some(plan)) = (controller, req.plan.as_mut()) {
            plan["config"]["controller"] = serde_json::Value::String(c.to_string());
        }
        if let (Some(v), Some(plan)) = (vehicle, req.plan.as_mut()) {
            plan["config"]["vehicle"] = serde_json::Value::String(v.to_string());
        }
        let r = client.post("/api/v1/runs", &req).await?;
        if r.status != 201 {
            out.push(refused(job, format!("the server refused the run: {}", r.problem())));
            continue;
        }
        match r.parse::<Submitted>()?.runs.first().map(|r| r.id) {
            Some(id) => {
                run_of.insert(job.key(), id);
            }
            None => out.push(refused(job, "the server created no run".into())),
        }
    }
    // Each run is read back as soon as it has ended (downloaded here, parsed on a blocking
    // thread while the later ones still run); the runs start in submission order.
    let total = run_of.len();
    let mut reading = Vec::new();
    for job in jobs {
        let Some(&id) = run_of.get(&job.key()) else { continue };
        let v = loop {
            let v: RunDetails =
                ok(client.get(&format!("/api/v1/runs/{id}")).await?, &format!("run {id}"))?.parse()?;
            if v.run.status.is_final() {
                break v;
            }
            tokio::time::sleep(POLL).await;
        };
        let file = tmp.join(format!("run-{id}.mcap"));
        let saved = match client.get(&format!("/api/v1/runs/{id}/mcap")).await? {
            r if r.status == 200 => {
                std::fs::write(&file, &r.body).map_err(|e| format!("{}: {e}", file.display()))
            }
            r => Err(r.problem()),
        };
        let mut job = job.clone();
        if let Some(path) = &flown {
            job.plan.config.controller.clone_from(path);
        }
        if let Some(path) = &flown_vehicle {
            job.plan.config.vehicle.clone_from(path);
        }
        reading.push((
            id,
            tokio::task::spawn_blocking(move || {
                let rec = saved.and_then(|()| record::read(&file).map_err(|e| e.to_string()));
                let _ = std::fs::remove_file(&file);
                executed(&job, &v, rec)
            }),
        ));
        progress(reading.len(), total);
    }
    for (id, task) in reading {
        out.push(
            task.await.map_err(|source| SuiteError::Task { what: format!("reading run {id}"), source })?,
        );
    }
    for path in [flown, flown_vehicle].into_iter().flatten() {
        if path.starts_with(tmp.to_string_lossy().as_ref()) {
            let _ = std::fs::remove_file(path);
        }
    }
    let _ = std::fs::remove_dir(&tmp);
    Ok((out, run_of))
}

/// The controller `id` (a preset's name or a stored version's hash) as this side can load
/// it: a preset by its name, a stored version by its file fetched from the server into `dir`.
async fn local_controller(client: &Client, id: &str, dir: &std::path::Path) -> Result<String, SuiteError> {
    if model::controller::Controller::load(id).is_ok() {
        return Ok(id.to_string());
    }
    let what = format!("controller {id}");
    let v = ok(client.get(&format!("/api/v1/controllers/{id}")).await?, &what)?.json()?;
    let source = v.get("source").filter(|s| s.is_object()).ok_or_else(|| SuiteError::Refused {
        what: what.clone(),
        problem: "the server sent no controller file to compute the predictions with".into(),
    })?;
    let safe: String = id.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
    let path = dir.join(format!("controller-{safe}.json"));
    std::fs::write(&path, source.to_string())
        .map_err(|source| SuiteError::Io { what: path.display().to_string(), source })?;
    Ok(path.to_string_lossy().into_owned())
}

/// The vehicle `id` (a preset's name, or a stored NAME@VERSION) as this side can load it: a
/// preset by its name, a stored version by its TOML fetched from the server into `dir`.
async fn local_vehicle(client: &Client, id: &str, dir: &std::path::Path) -> Result<String, SuiteError> {
    if model::vehicle::VehicleConfig::preset_names().any(|n| n == id) {
        return Ok(id.to_string());
    }
    let what = format!("vehicle {id}");
    let v = ok(client.get(&format!("/api/v1/vehicles/{id}")).await?, &what)?.json()?;
    let source = v.get("source").and_then(|s| s.as_str()).ok_or_else(|| SuiteError::Refused {
        what: what.clone(),
        problem: "the server sent no vehicle file to compute the predictions with".into(),
    })?;
    let safe: String = id.chars().map(|c| if c.is_ascii_alphanumeric() { c } else { '-' }).collect();
    let path = dir.join(format!("vehicle-{safe}.toml"));
    std::fs::write(&path, source)
        .map_err(|source| SuiteError::Io { what: path.display().to_string(), source })?;
    Ok(path.to_string_lossy().into_owned())
}

/// What every case of a suite run through a server flies instead of its scenario's own, when
/// named: a controller version and a vehicle (each as the server names it).
#[derive(Clone, Copy, Debug, Default)]
pub struct Flown<'a> {
    pub controller: Option<&'a str>,
    pub vehicle: Option<&'a str>,
}

/// A suite run through a server from a blocking caller (the `hssv` binary): its own
/// runtime, the client (`HSSV_TOKEN` is its token), and which run each job became.
pub struct Remote {
    rt: tokio::runtime::Runtime,
    client: Client,
    run_of: HashMap<JobKey, i64>,
    started_ms: i64,
    /// The controller version every case flies and the suite verifies, when one is named.
    controller: Option<String>,
    /// The vehicle every case flies (a preset or NAME@VERSION), when one is named.
    vehicle: Option<String>,
}

impl Remote {
    /// A client of the server at `url`.
    pub fn connect(url: &str) -> Result<Self, SuiteError> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .enable_all()
            .build()
            .map_err(|source| SuiteError::Io { what: "cannot start".into(), source })?;
        let started_ms = crate::clock::now_ms();
        Ok(Self {
            rt,
            client: Client::new(url)?,
            run_of: HashMap::new(),
            started_ms,
            controller: None,
            vehicle: None,
        })
    }

    /// Every case flies this controller version (NAME@VERSION, a preset or a hash), and the
    /// stored suite run verifies it (or revokes it when it fails). Checked on the server first.
    pub fn with_controller(mut self, id: &str) -> Result<Self, SuiteError> {
        let path = format!("/api/v1/controllers/{id}/state");
        let r = self.rt.block_on(self.client.get(&path))?;
        let v = ok(r, &format!("controller {id}"))?.json()?;
        // A preset flies by its name; a stored version by its hash.
        let key = if v["origin"] == "preset" { "name" } else { "hash" };
        self.controller = Some(v[key].as_str().map_or_else(|| id.to_string(), str::to_string));
        Ok(self)
    }

    /// Every case flies this vehicle (a preset, or a stored NAME@VERSION; a stored name alone
    /// is pinned to its newest version now). Checked on the server first.
    pub fn with_vehicle(mut self, id: &str) -> Result<Self, SuiteError> {
        let r = self.rt.block_on(self.client.get(&format!("/api/v1/vehicles/{id}")))?;
        let v = ok(r, &format!("vehicle {id}"))?.json()?;
        let exact = v["ref"].as_str().or_else(|| v["name"].as_str()).unwrap_or(id);
        self.vehicle = Some(exact.to_string());
        Ok(self)
    }

    /// The vehicle and controller a plan names, as files this side can load (what `hssv check
    /// --server` validates with): each kept when it loads here (a preset or a file), else fetched
    /// from the server into `dir` (a stored vehicle or a stored controller version).
    pub fn local_models(
        &self,
        vehicle: &str,
        controller: &str,
        dir: &std::path::Path,
    ) -> Result<(String, String), SuiteError> {
        self.rt.block_on(async {
            let vehicle = if model::vehicle::VehicleConfig::load(vehicle).is_ok() {
                vehicle.to_string()
            } else {
                local_vehicle(&self.client, vehicle, dir).await?
            };
            let controller = if model::controller::Controller::load(controller).is_ok() {
                controller.to_string()
            } else {
                // NAME@VERSION is one stored version: its file is served by its hash.
                let id = match controller.rsplit_once('@') {
                    Some(_) => {
                        let path = format!("/api/v1/controllers/{controller}/state");
                        let r = ok(self.client.get(&path).await?, &format!("controller {controller}"))?;
                        r.json()?["hash"].as_str().map_or_else(|| controller.to_string(), str::to_string)
                    }
                    None => controller.to_string(),
                };
                local_controller(&self.client, &id, dir).await?
            };
            Ok((vehicle, controller))
        })
    }

    /// The vehicle every case flies, as the server names it, when one is named.
    pub fn vehicle(&self) -> Option<&str> {
        self.vehicle.as_deref()
    }

    /// The server's URL.
    pub fn url(&self) -> String {
        self.client.url()
    }

    /// Runs the jobs on the server (see [`obtain`]).
    pub fn run(
        &mut self,
        suite: &Suite,
        jobs: &[Job],
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<Vec<Executed>, SuiteError> {
        let (runs, run_of) = self.rt.block_on(obtain(
            &self.client,
            suite,
            jobs,
            progress,
            Flown { controller: self.controller.as_deref(), vehicle: self.vehicle.as_deref() },
        ))?;
        self.run_of = run_of;
        Ok(runs)
    }

    /// Stores the judged suite on the server (trigger `cli`) with the scenarios and baseline it
    /// was judged with (the server hashes them itself); the server answers whether it moved any
    /// controller's state.
    pub fn store(
        &self,
        report: &regress::SuiteReport,
        files: &regress::ContentFiles,
    ) -> Result<SuiteStored, SuiteError> {
        let cases = super::cases(report, &self.run_of);
        let body = JudgedSuite {
            trigger: CliTrigger::Cli,
            name: report.name.clone(),
            started_at: Some(crate::clock::rfc3339(self.started_ms)),
            status: super::status(report),
            cases: cases.iter().map(crate::views::suite_case).collect(),
            controller: self.controller.clone(),
            content_hash: Some(files.hash()),
            files: Some(api::suites::SuiteFiles {
                scenarios: files.scenarios.clone(),
                baseline: files.baseline.clone(),
            }),
        };
        self.rt.block_on(store(&self.client, &body))
    }
}

/// Stores a suite judged here on the server (trigger `cli`).
pub async fn store(client: &Client, body: &JudgedSuite) -> Result<SuiteStored, SuiteError> {
    let r = ok(client.post("/api/v1/suites", body).await?, "storing the suite run")?;
    Ok(r.parse::<SuiteStored>()?)
}
