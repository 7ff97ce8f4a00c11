-- Tunnel sessions: a day at the water tunnel as one record (docs/operations.md, "Tunnel
-- sessions"). A session is opened by an operator and closed by one; at most one is open at a
-- time (`open_slot` is 1 while open and NULL once closed, and NULLs never collide in a UNIQUE
-- column). The runs of a session are those queued while it was open (submitted_at within
-- [opened_at, closed_at)), so no run row changes. `preconditions_json` is the conditions a
-- rig run of the session needs (docs/model.md §14).
CREATE TABLE sessions (
    id                  INTEGER PRIMARY KEY,
    tunnel              TEXT NOT NULL,
    vehicle             TEXT NOT NULL,
    controllers_json    TEXT NOT NULL,
    crew_json           TEXT NOT NULL,
    purpose             TEXT NOT NULL,
    preconditions_json  TEXT,
    opened_by           TEXT NOT NULL,
    opened_at           INTEGER NOT NULL,
    closed_by           TEXT,
    closed_at           INTEGER,
    open_slot           INTEGER UNIQUE CHECK (open_slot = 1)
);
CREATE INDEX sessions_by_opened ON sessions (opened_at);

-- The crew's notes: time-stamped, by their author, attached to the run running when written.
CREATE TABLE session_notes (
    id          INTEGER PRIMARY KEY,
    session_id  INTEGER NOT NULL REFERENCES sessions(id),
    run_id      INTEGER REFERENCES runs(id),
    author      TEXT NOT NULL,
    at          INTEGER NOT NULL,
    text        TEXT NOT NULL
);
CREATE INDEX session_notes_by_session ON session_notes (session_id, at);
CREATE INDEX session_notes_by_run ON session_notes (run_id);

-- The tunnel's measured conditions over a session, thinned to at most one row a second
-- (docs/model.md §14: speed, static pressure, water temperature, cavity pressure, σ).
CREATE TABLE session_conditions (
    session_id          INTEGER NOT NULL REFERENCES sessions(id),
    at                  INTEGER NOT NULL,
    speed_m_s           REAL NOT NULL,
    static_pressure_pa  REAL NOT NULL,
    water_temp_c        REAL NOT NULL,
    cavity_pressure_pa  REAL NOT NULL,
    sigma               REAL NOT NULL,
    PRIMARY KEY (session_id, at)
);

-- The conditions measured at a run's start, which its predictions used, beside the vehicle
-- file's values they replaced.
CREATE TABLE run_conditions (
    run_id              INTEGER PRIMARY KEY REFERENCES runs(id),
    at                  INTEGER NOT NULL,
    speed_m_s           REAL NOT NULL,
    static_pressure_pa  REAL NOT NULL,
    water_temp_c        REAL NOT NULL,
    cavity_pressure_pa  REAL NOT NULL,
    sigma               REAL NOT NULL,
    file_speed_m_s      REAL NOT NULL,
    file_sigma          REAL NOT NULL
);
