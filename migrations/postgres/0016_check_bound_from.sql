-- Where a check's bound came from, as a field and not only inside its message: script (the
-- script wrote the check, or changed the envelope limit), vehicle (the vehicle file's
-- [envelope]), rig (the rig's [rig.limits]) or built_in (the built-in envelope default). NULL
-- for a report, a check with no such bound, and checks stored before this migration.
ALTER TABLE checks ADD COLUMN bound_from TEXT;
