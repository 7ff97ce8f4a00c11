-- Controller promotion: every stored controller version has a state on its way to the
-- rig. `hash` is the version's content hash (controllers.hash, or a preset's); `version`
-- numbers the versions stored under one name from 1 (NAME@VERSION). `state` is draft,
-- verified, approved, failed_verification or retired. `verified_suite_id` is the suite run
-- that last passed with exactly this version, `failed_suite_id` the one that last failed
-- with it; `approved_by`/`approved_at` the operator who approved it for the rig. A preset
-- without a row here is approved by configuration. Times are integer ms since the epoch.
CREATE TABLE controller_states (
    hash               TEXT PRIMARY KEY,
    name               TEXT NOT NULL,
    version            BIGINT NOT NULL,
    state              TEXT NOT NULL,
    verified_suite_id  BIGINT,
    verified_suite     TEXT,
    verified_at        BIGINT,
    approved_by        TEXT,
    approved_at        BIGINT,
    failed_suite_id    BIGINT,
    failed_at          BIGINT,
    retired_by         TEXT,
    retired_at         BIGINT,
    updated_at         BIGINT NOT NULL,
    UNIQUE (name, version)
);

-- Controllers stored before promotion existed start as drafts, numbered by upload order.
INSERT INTO controller_states (hash, name, version, state, updated_at)
SELECT hash, name, ROW_NUMBER() OVER (PARTITION BY name ORDER BY created_at, hash), 'draft', created_at
FROM controllers;

-- A suite run made with one named controller version (hssv regress --server --controller).
CREATE TABLE suite_controllers (
    suite_id         BIGINT PRIMARY KEY,
    controller_hash  TEXT NOT NULL
);

-- An operator's override of the approval check for one rig run, with the reason.
CREATE TABLE run_overrides (
    run_id            BIGINT PRIMARY KEY,
    controller_hash   TEXT NOT NULL,
    controller_state  TEXT NOT NULL,
    operator          TEXT NOT NULL,
    reason            TEXT NOT NULL,
    created_at        BIGINT NOT NULL
);
