-- Stored assessments on PostgreSQL (the SQLite table of migrations/0009), laid out like the
-- evaluations of 0003: `seq` the insertion order, `id` the UUID v7's 16 bytes, `time` the
-- session time with +Infinity for none, `created_at` Unix milliseconds; `request`,
-- `response` and `input` raw-deflate compressed.
CREATE TABLE assessments (
    seq           BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id            BYTEA            NOT NULL UNIQUE,
    session       TEXT,
    time          DOUBLE PRECISION NOT NULL,
    created_at    BIGINT           NOT NULL,
    model_version TEXT             NOT NULL,
    request       BYTEA            NOT NULL,
    response      BYTEA            NOT NULL,
    input         BYTEA            NOT NULL
);

CREATE INDEX assessments_by_session ON assessments (session, time, seq)
    WHERE session IS NOT NULL;

ALTER TABLE assessments ALTER COLUMN request SET STORAGE EXTERNAL;
ALTER TABLE assessments ALTER COLUMN response SET STORAGE EXTERNAL;
ALTER TABLE assessments ALTER COLUMN input SET STORAGE EXTERNAL;
