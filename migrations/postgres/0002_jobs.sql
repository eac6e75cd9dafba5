-- Scenario batch jobs on PostgreSQL: the queue and every result (the SQLite schema of
-- migrations/0002_jobs.sql, with the lease of a shared queue).
--
-- Numbered as the SQLite migration it mirrors; evaluations (0001) and drivers (0003...) are
-- not stored in PostgreSQL yet, so those numbers are free here.
--
-- Several worker processes claim runs with `FOR UPDATE SKIP LOCKED`. A claim sets `status`
-- running, bumps `attempt` (the lease token) and sets `lease_until`; the worker's heartbeat
-- moves `lease_until` forward. A run whose lease has expired (its worker killed or cut off)
-- is claimable again, with a new `attempt`, so the old worker's late completion matches no
-- row and stores nothing. `run_results` is UNIQUE on (job_seq, run_index).
--
-- Times are milliseconds since the Unix epoch, UTC. `seq` is the insertion order (paging).
CREATE TABLE jobs (
    seq             BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id              TEXT    NOT NULL UNIQUE,
    status          TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    total           BIGINT  NOT NULL,
    completed       BIGINT  NOT NULL DEFAULT 0,
    failed          BIGINT  NOT NULL DEFAULT 0,
    created_at      BIGINT  NOT NULL,
    started_at      BIGINT,
    finished_at     BIGINT,
    error           TEXT,
    -- The client's Idempotency-Key (shared by every serve process) and the SHA-256 of the
    -- canonical request body.
    idempotency_key TEXT    UNIQUE,
    request_hash    BYTEA   NOT NULL
);

CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_finished_at ON jobs (finished_at) WHERE finished_at IS NOT NULL;

CREATE TABLE job_runs (
    job_seq     BIGINT  NOT NULL REFERENCES jobs (seq) ON DELETE CASCADE,
    run_index   BIGINT  NOT NULL,
    kind        TEXT    NOT NULL CHECK (kind IN ('scenario', 'max_speed')),
    work        TEXT    NOT NULL,
    status      TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempt     BIGINT  NOT NULL DEFAULT 0,
    claimed_at  BIGINT,
    lease_until BIGINT,
    finished_at BIGINT,
    error       TEXT,
    PRIMARY KEY (job_seq, run_index)
);

CREATE INDEX job_runs_queued ON job_runs (job_seq, run_index) WHERE status = 'queued';
CREATE INDEX job_runs_running ON job_runs (lease_until) WHERE status = 'running';

CREATE TABLE run_results (
    job_seq     BIGINT  NOT NULL,
    run_index   BIGINT  NOT NULL,
    summary     TEXT    NOT NULL,
    trace       BYTEA   NOT NULL,
    trace_rows  BIGINT  NOT NULL,
    PRIMARY KEY (job_seq, run_index),
    FOREIGN KEY (job_seq, run_index) REFERENCES job_runs (job_seq, run_index) ON DELETE CASCADE
);

-- Traces are gzip'd already: TOAST stores them out of line without compressing them again.
ALTER TABLE run_results ALTER COLUMN trace SET STORAGE EXTERNAL;
