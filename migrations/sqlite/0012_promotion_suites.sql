-- Which suite runs may move a controller's state: only a run of a suite the server names in
-- [promotion] suites, judged with exactly the content that suite's hash pins (its scenarios and
-- its stored baseline). `content_hash` is the hash of the suite the run was judged with (NULL
-- when the client sent none, and for suite runs stored before this migration); `promotes` is 1
-- when the run moved (or, passing or failing, was allowed to move) controller states, 0 when it
-- is evidence only, and `promotion_note` says why not.
ALTER TABLE suites ADD COLUMN content_hash TEXT;
ALTER TABLE suites ADD COLUMN promotes INTEGER NOT NULL DEFAULT 0;
ALTER TABLE suites ADD COLUMN promotion_note TEXT;
-- The content hash of the suite that last verified a version, shown to the approver.
ALTER TABLE controller_states ADD COLUMN verified_suite_hash TEXT;
