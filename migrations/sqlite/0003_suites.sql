-- Stored runs of the nightly regression suite (issue 10). A suite run's cases are ordinary
-- runs (history, trends, recordings), linked here; what the suite judged is kept beside them.
-- Times are integer ms since the Unix epoch (UTC); for a scheduled suite on the test clock
-- they are that clock's.

-- One run of the suite. `trigger` is schedule, manual or cli; `status` running, passed,
-- failed or error; `total` counts test cases, `failed` those that failed, `errors` those
-- that could not be made.
CREATE TABLE suites (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL,
    trigger       TEXT NOT NULL,
    status        TEXT NOT NULL,
    scheduled_at  INTEGER,
    started_at    INTEGER NOT NULL,
    finished_at   INTEGER,
    total         INTEGER NOT NULL DEFAULT 0,
    failed        INTEGER NOT NULL DEFAULT 0,
    errors        INTEGER NOT NULL DEFAULT 0,
    error         TEXT
);
CREATE INDEX suites_by_started ON suites (started_at);

-- Each test case: a nominal run or a robustness entry, its verdict, the metrics it
-- measured (name → value, the judged statistic for a robustness entry) and its runs.
CREATE TABLE suite_cases (
    suite_id      INTEGER NOT NULL REFERENCES suites(id),
    position      INTEGER NOT NULL,
    name          TEXT NOT NULL,
    scenario      TEXT NOT NULL,
    kind          TEXT NOT NULL,
    verdict       TEXT NOT NULL,
    time_s        REAL NOT NULL,
    metrics_json  TEXT NOT NULL,
    run_ids_json  TEXT NOT NULL,
    PRIMARY KEY (suite_id, position)
) WITHOUT ROWID;

-- What failed in a case: the metric that moved with its measured and baseline values and
-- the tolerance it broke (`bound`), or a check, trace, agreement or error finding.
CREATE TABLE suite_failures (
    id             INTEGER PRIMARY KEY,
    suite_id       INTEGER NOT NULL REFERENCES suites(id),
    case_position  INTEGER NOT NULL,
    scenario       TEXT NOT NULL,
    kind           TEXT NOT NULL,
    metric         TEXT,
    measured       REAL,
    baseline       REAL,
    bound          TEXT,
    message        TEXT NOT NULL
);
CREATE INDEX suite_failures_by_suite ON suite_failures (suite_id, id);

-- The runs a suite submitted.
CREATE TABLE suite_runs (
    suite_id  INTEGER NOT NULL REFERENCES suites(id),
    run_id    INTEGER NOT NULL REFERENCES runs(id),
    PRIMARY KEY (suite_id, run_id)
) WITHOUT ROWID;
CREATE INDEX suite_runs_by_run ON suite_runs (run_id);
