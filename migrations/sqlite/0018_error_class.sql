-- Whose fault a run's error is (docs/commands.md, the exit codes): `input` (its plan, vehicle
-- or configuration) or `environment` (a rig, socket or folder that cannot be reached); NULL
-- for a run without an error and for runs stored before this migration.
ALTER TABLE runs ADD COLUMN error_class TEXT;
