-- Stored vehicles, versioned by name (issue 11): uploaded TOML files and vehicles
-- identified from stored runs. Each version keeps its TOML text and the file a run loads;
-- `origin` is `uploaded` or `identified`, `provenance_json` says how an identified one was
-- made (the runs, the fits). Scenarios name a stored vehicle like a preset, `name` for the
-- newest version or `name@N` for version N.
CREATE TABLE vehicles (
    id               INTEGER PRIMARY KEY,
    name             TEXT NOT NULL,
    version          INTEGER NOT NULL,
    hash             TEXT NOT NULL,
    source           TEXT NOT NULL,
    file             TEXT NOT NULL,
    origin           TEXT NOT NULL,
    provenance_json  TEXT,
    created_at       INTEGER NOT NULL,
    UNIQUE (name, version)
);
CREATE INDEX vehicles_by_hash ON vehicles (hash);
