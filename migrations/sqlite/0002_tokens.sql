-- API tokens (issue 6): who may read, queue work, or run the rig. Only a token's SHA-256
-- is stored; the token itself is printed once when it is created. A revoked token keeps its
-- row (its name stays on the runs it queued) and is refused from the moment revoked_at is set.
CREATE TABLE tokens (
    id            INTEGER PRIMARY KEY,
    name          TEXT NOT NULL,
    role          TEXT NOT NULL CHECK (role IN ('viewer', 'engineer', 'operator')),
    hash          TEXT NOT NULL UNIQUE,
    created_at    INTEGER NOT NULL,
    revoked_at    INTEGER,
    last_used_at  INTEGER
);
-- A name belongs to one live token at a time (a revoked one may be replaced).
CREATE UNIQUE INDEX tokens_live_name ON tokens (name) WHERE revoked_at IS NULL;

-- Who queued a run (the token's name; `local` without auth; NULL for runs of older schemas).
ALTER TABLE runs ADD COLUMN owner TEXT;
CREATE INDEX runs_by_owner ON runs (owner, status);
