-- Scenario batch jobs: the queue and every result.
--
-- A job is a list of runs; a run is one scenario or one upward max-speed scan. The runs
-- are the queue: a worker claims the oldest queued run (`status` queued -> running, with
-- `attempt` bumped as its lease token), and completes it in one transaction that inserts
-- its result, marks it succeeded and counts it on its job. `run_results` is UNIQUE on
-- (job_seq, run_index), so a run is stored at most once even if a claim is replayed; on
-- start, runs left `running` by a crash go back to `queued`.
--
-- Times are milliseconds since the Unix epoch, UTC. `seq` is the insertion order (paging).
CREATE TABLE jobs (
    seq             INTEGER PRIMARY KEY,
    id              TEXT    NOT NULL UNIQUE,
    status          TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    total           INTEGER NOT NULL,
    completed       INTEGER NOT NULL DEFAULT 0,
    failed          INTEGER NOT NULL DEFAULT 0,
    created_at      INTEGER NOT NULL,
    started_at      INTEGER,
    finished_at     INTEGER,
    error           TEXT,
    -- The client's Idempotency-Key and the SHA-256 of the canonical request body.
    idempotency_key TEXT    UNIQUE,
    request_hash    BLOB    NOT NULL
);

CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_finished_at ON jobs (finished_at) WHERE finished_at IS NOT NULL;

-- One row per run. `work` is the run's JSON (kind, the flat spec with driver profiles
-- already copied in, the grid assignments, the scan's speeds).
CREATE TABLE job_runs (
    job_seq     INTEGER NOT NULL REFERENCES jobs (seq) ON DELETE CASCADE,
    run_index   INTEGER NOT NULL,
    kind        TEXT    NOT NULL CHECK (kind IN ('scenario', 'max_speed')),
    work        TEXT    NOT NULL,
    status      TEXT    NOT NULL
        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    attempt     INTEGER NOT NULL DEFAULT 0,
    claimed_at  INTEGER,
    finished_at INTEGER,
    error       TEXT,
    PRIMARY KEY (job_seq, run_index)
) WITHOUT ROWID;

-- The queue's order: oldest job first, then by index.
CREATE INDEX job_runs_queued ON job_runs (job_seq, run_index) WHERE status = 'queued';
CREATE INDEX job_runs_running ON job_runs (job_seq) WHERE status = 'running';

-- The result of a succeeded run: the summary (JSON text) and the trace, a gzip'd CSV.
CREATE TABLE run_results (
    job_seq     INTEGER NOT NULL,
    run_index   INTEGER NOT NULL,
    summary     TEXT    NOT NULL,
    trace       BLOB    NOT NULL,
    trace_rows  INTEGER NOT NULL,
    UNIQUE (job_seq, run_index),
    FOREIGN KEY (job_seq, run_index) REFERENCES job_runs (job_seq, run_index) ON DELETE CASCADE
);
