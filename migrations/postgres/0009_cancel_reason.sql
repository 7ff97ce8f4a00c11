-- The PostgreSQL twin of migrations/sqlite/0009_cancel_reason.sql (the same SQL).
-- Who asked to cancel or abort a run (a token's name) and the reason they gave; the same
-- words are stored as one of the run's events.
ALTER TABLE runs ADD COLUMN cancelled_by TEXT;
ALTER TABLE runs ADD COLUMN cancel_reason TEXT;
