-- A check's evidence as fields, not only inside its message: the bound as numbers
-- (limit_op is <, <=, >, >=, abs<, abs<= or near, limit_value and the tolerance in
-- limit_unit or, with limit_tolerance_unit '%', in percent of the value), the margin
-- (how far measured is inside the bound, negative outside) and the pitch step a per-step
-- check is about (its 0-based index and the time of its jump, s). NULL for a report and
-- for checks stored before this migration.
ALTER TABLE checks ADD COLUMN limit_op TEXT;
ALTER TABLE checks ADD COLUMN limit_value REAL;
ALTER TABLE checks ADD COLUMN limit_unit TEXT;
ALTER TABLE checks ADD COLUMN limit_tolerance REAL;
ALTER TABLE checks ADD COLUMN limit_tolerance_unit TEXT;
ALTER TABLE checks ADD COLUMN margin REAL;
ALTER TABLE checks ADD COLUMN step_index INTEGER;
ALTER TABLE checks ADD COLUMN step_t_s REAL;
