-- The PostgreSQL twin of migrations/sqlite/0013_embedded_agent.sql (BIGINT for INTEGER).
-- The server's own workers are an agent too (design decision 7): they lease runs with the
-- same claims and store them with the same batched reports as `hssv agent`. Their row is
-- marked here: it is not listed among the lab's agents, a request of the agent protocol
-- cannot act as it, and its leases do not lapse (the server recovers its own runs at start).
ALTER TABLE agents ADD COLUMN embedded BIGINT NOT NULL DEFAULT 0;
