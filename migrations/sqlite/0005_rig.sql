-- Rig runs (issue 8): every stored event gets a severity — `info`, `warning` (a fault the
-- run survived, e.g. lost records) or `error` (a safety trip that aborted the run). A run's
-- status may now also be `aborted` (a safety trip or an operator abort of a rig run); its
-- reason is in `runs.error`.
ALTER TABLE events ADD COLUMN level TEXT NOT NULL DEFAULT 'info';
