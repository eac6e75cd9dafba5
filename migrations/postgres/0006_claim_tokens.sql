-- Lease tokens that stay unique across a crash of the PostgreSQL server.
--
-- Claims and heartbeats now commit without waiting for their WAL to reach the disk
-- (src/service/jobs/pg_queue.rs explains why that loses nothing). A claim lost in a server
-- crash may already have been handed to a worker; had the token stayed `attempt + 1`, the
-- next claim of that run after the restart would hand out the same token a second time.
-- From here on a claim sets `attempt` to the server's clock in microseconds (or the old
-- token + 1 if that is larger), which after a restart is past any token handed out before
-- the crash. `claims` keeps what `attempt` counted until now: how often the run was claimed.
ALTER TABLE job_runs ADD COLUMN claims BIGINT NOT NULL DEFAULT 0;
UPDATE job_runs SET claims = attempt;
