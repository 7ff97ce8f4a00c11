-- The first schema of the hssv store (design decision 4): what is queried lives here,
-- the time series live in one MCAP file per run under the data folder.
-- Times are integer milliseconds since the Unix epoch (UTC). JSON columns hold text.
-- Migrations only add: a later one may add tables, columns and indexes, never drop or rename.

-- A scenario is a name; its sources are versions, each kept forever by content hash.
CREATE TABLE scenarios (
    id          INTEGER PRIMARY KEY,
    name        TEXT NOT NULL UNIQUE,
    created_at  INTEGER NOT NULL
);

CREATE TABLE scenario_versions (
    id            INTEGER PRIMARY KEY,
    scenario_id   INTEGER NOT NULL REFERENCES scenarios(id),
    version       INTEGER NOT NULL,
    source        TEXT NOT NULL,
    content_hash  TEXT NOT NULL,
    created_at    INTEGER NOT NULL,
    UNIQUE (scenario_id, version),
    UNIQUE (scenario_id, content_hash)
);

-- Uploaded controllers, stored by the content hash of their dynamics; the file itself is
-- kept under the data folder so a run can load exactly this controller.
CREATE TABLE controllers (
    hash           TEXT PRIMARY KEY,
    name           TEXT NOT NULL,
    description    TEXT,
    source         TEXT NOT NULL,
    file           TEXT NOT NULL,
    analysis_json  TEXT,
    created_at     INTEGER NOT NULL
);
CREATE INDEX controllers_by_name ON controllers (name, created_at);

-- The runs of one sweep submission.
CREATE TABLE campaigns (
    id                   INTEGER PRIMARY KEY,
    name                 TEXT NOT NULL,
    scenario_version_id  INTEGER NOT NULL REFERENCES scenario_versions(id),
    axes_json            TEXT NOT NULL,
    run_count            INTEGER NOT NULL,
    created_at           INTEGER NOT NULL
);

-- One run of one concrete plan (a sweep point or a whole plan). `status` is queued,
-- running, done, cancelled or interrupted; `verdict` (not_set, pass, inconclusive, fail,
-- aborted, error) is set when the run ends. vehicle / controller / controller_hash / seed
-- are what actually ran, filled in when the run ends.
CREATE TABLE runs (
    id                   INTEGER PRIMARY KEY,
    scenario_version_id  INTEGER NOT NULL REFERENCES scenario_versions(id),
    campaign_id          INTEGER REFERENCES campaigns(id),
    sweep_index          INTEGER,
    params_json          TEXT NOT NULL DEFAULT '{}',
    overrides_json       TEXT NOT NULL DEFAULT '{}',
    plan_json            TEXT NOT NULL,
    backend              TEXT NOT NULL,
    priority             INTEGER NOT NULL DEFAULT 0,
    realtime             INTEGER NOT NULL DEFAULT 0,
    status               TEXT NOT NULL,
    verdict              TEXT,
    error                TEXT,
    vehicle              TEXT NOT NULL,
    controller           TEXT NOT NULL,
    controller_hash      TEXT,
    seed                 INTEGER,
    steps_json           TEXT,
    submitted_at         INTEGER NOT NULL,
    started_at           INTEGER,
    finished_at          INTEGER
);
CREATE INDEX runs_by_status ON runs (status, priority DESC, id);
CREATE INDEX runs_by_campaign ON runs (campaign_id, sweep_index);
CREATE INDEX runs_by_scenario ON runs (scenario_version_id);
CREATE INDEX runs_by_submitted ON runs (submitted_at);

-- The flat metrics of a run (spec §12), in the metric's own unit.
CREATE TABLE metrics (
    run_id  INTEGER NOT NULL REFERENCES runs(id),
    name    TEXT NOT NULL,
    value   REAL,
    PRIMARY KEY (run_id, name)
) WITHOUT ROWID;

-- Each evaluated expectation or assertion, with the measured value beside its bound.
CREATE TABLE checks (
    id               INTEGER PRIMARY KEY,
    run_id           INTEGER NOT NULL REFERENCES runs(id),
    position         INTEGER NOT NULL,
    name             TEXT NOT NULL,
    kind             TEXT NOT NULL,
    verdict          TEXT NOT NULL,
    measured         REAL,
    bound            TEXT NOT NULL,
    first_failure_s  REAL,
    at               TEXT,
    message          TEXT NOT NULL
);
CREATE INDEX checks_by_run ON checks (run_id, position);

-- What happened to a run: status changes (kind `status`) and the loop's markers
-- (kind `loop`, with the run time `t_s`).
CREATE TABLE events (
    id       INTEGER PRIMARY KEY,
    run_id   INTEGER NOT NULL REFERENCES runs(id),
    at       INTEGER NOT NULL,
    t_s      REAL,
    kind     TEXT NOT NULL,
    message  TEXT NOT NULL
);
CREATE INDEX events_by_run ON events (run_id, id);

-- Files a run produced; `path` is relative to the data folder. `complete` is 0 for the
-- `.mcap.part` of an interrupted run (readable up to its last flushed chunk).
CREATE TABLE artifacts (
    id          INTEGER PRIMARY KEY,
    run_id      INTEGER NOT NULL REFERENCES runs(id),
    kind        TEXT NOT NULL,
    path        TEXT NOT NULL,
    bytes       INTEGER NOT NULL,
    complete    INTEGER NOT NULL,
    created_at  INTEGER NOT NULL
);
CREATE INDEX artifacts_by_run ON artifacts (run_id);
