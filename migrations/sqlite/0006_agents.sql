-- Agents (design decision 7): processes on the rig computer and on simulation hosts that
-- claim runs with a lease, fly them and report them. A claimed run is `running` with the
-- agent that holds it and when its lease expires (ms since the epoch); a lease that expires
-- sends a simulated run back to the queue (each attempt kept in run_attempts, at most the
-- configured number) and ends a rig run `aborted`. Runs the server's own workers fly have
-- no agent.
CREATE TABLE agents (
    id             INTEGER PRIMARY KEY,
    name           TEXT NOT NULL,
    token_name     TEXT,
    sim_slots      INTEGER NOT NULL,
    rig            TEXT,
    rig_json       TEXT,
    registered_at  INTEGER NOT NULL,
    last_seen_at   INTEGER NOT NULL
);

ALTER TABLE runs ADD COLUMN agent_id INTEGER REFERENCES agents(id);
ALTER TABLE runs ADD COLUMN lease_expires_at INTEGER;
ALTER TABLE runs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0;
-- The rig a run must fly on, in a lab with several (NULL: any rig).
ALTER TABLE runs ADD COLUMN rig TEXT;
CREATE INDEX runs_by_agent ON runs (agent_id, status);
CREATE INDEX runs_by_lease ON runs (status, lease_expires_at);

-- Every attempt at a run by an agent: who, when, and how it ended (`done`, `lease lost`, …).
CREATE TABLE run_attempts (
    id          INTEGER PRIMARY KEY,
    run_id      INTEGER NOT NULL REFERENCES runs(id),
    attempt     INTEGER NOT NULL,
    agent_id    INTEGER NOT NULL REFERENCES agents(id),
    started_at  INTEGER NOT NULL,
    ended_at    INTEGER,
    outcome     TEXT
);
CREATE INDEX run_attempts_by_run ON run_attempts (run_id, attempt);

-- Tokens get the `agent` role (claim and report runs, nothing else). SQLite cannot change a
-- CHECK constraint in place, so the table is rebuilt with the same rows.
CREATE TABLE tokens_new (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL,
    role          TEXT NOT NULL CHECK (role IN ('viewer', 'engineer', 'operator', 'agent')),
    hash          TEXT NOT NULL UNIQUE,
    created_at    INTEGER NOT NULL,
    revoked_at    INTEGER,
    last_used_at  INTEGER
);
INSERT INTO tokens_new (id, name, role, hash, created_at, revoked_at, last_used_at)
    SELECT id, name, role, hash, created_at, revoked_at, last_used_at FROM tokens;
DROP TABLE tokens;
ALTER TABLE tokens_new RENAME TO tokens;
CREATE UNIQUE INDEX tokens_live_name ON tokens (name) WHERE revoked_at IS NULL;
