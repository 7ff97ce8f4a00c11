-- The PostgreSQL twin of migrations/sqlite/0015_cavity_state.sql (BIGINT for INTEGER).
-- The cavity's state with each stored reading of the tunnel's conditions (docs/model.md §14):
-- `cavity_established` (the acquisition sees a cavity) and `ventilated` (ventilation air is
-- flowing), 1 or 0; NULL for readings stored before this migration, whose state was not kept.
ALTER TABLE run_conditions ADD COLUMN cavity_established BIGINT;
ALTER TABLE run_conditions ADD COLUMN ventilated BIGINT;
ALTER TABLE session_conditions ADD COLUMN cavity_established BIGINT;
ALTER TABLE session_conditions ADD COLUMN ventilated BIGINT;
