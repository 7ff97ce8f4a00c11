-- A campaign's statistics so far, merged batch by batch as its runs are reported
-- (`campaign::merged::Merged` as JSON), so its end reads this row instead of every point.
ALTER TABLE campaigns ADD COLUMN merged_json TEXT;
