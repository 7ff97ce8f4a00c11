-- The statistics of a finished campaign (every metric's distribution, every check's pass
-- fraction with its 95% interval) as JSON, written when its last run ends.
ALTER TABLE campaigns ADD COLUMN stats_json TEXT;
