-- Stored assessments (`POST /v1/snapshots/assess`, issue 18), beside the evaluations and
-- laid out like them: `seq` the insertion order, `id` the public UUID (16 bytes, v7),
-- `time` the session time with +Infinity for none, `created_at` Unix milliseconds.
-- `request` and `response` are the JSON bodies as received and sent, `input` the model's
-- input as assessed (the driver resolved from a preset or a profile, every default filled),
-- from which the plot is drawn again; all three raw-deflate compressed.
CREATE TABLE assessments (
    seq           INTEGER PRIMARY KEY,
    id            BLOB    NOT NULL UNIQUE,
    session       TEXT,
    time          REAL    NOT NULL,
    created_at    INTEGER NOT NULL,
    model_version TEXT    NOT NULL,
    request       BLOB    NOT NULL,
    response      BLOB    NOT NULL,
    input         BLOB    NOT NULL
);

CREATE INDEX assessments_by_session ON assessments (session, time, seq)
    WHERE session IS NOT NULL;
