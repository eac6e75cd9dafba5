-- Stored snapshot evaluations on PostgreSQL: the SQLite table of migrations/0001, 0005 and
-- 0008 in one, shared by every `serve` process on the database.
--
-- `seq` is the insertion order (retention by count, the tie-break of the session order);
-- with several processes inserting at once it is the order of their sequence draws. `id` is
-- the public UUID as its 16 bytes: ids are v7, whose first 48 bits are the creation time in
-- Unix milliseconds, big-endian, and bytea compares bytewise, so the unique index on `id`
-- orders them by age and serves retention by age (no index on `created_at`). `time` is the
-- session time in seconds, +Infinity when none was posted (double precision holds it), so
-- the session index needs no NULL handling. `request`, `response` and `original` are
-- raw-deflate compressed already: stored without TOAST compression.
CREATE TABLE evaluations (
    seq                 BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id                  BYTEA            NOT NULL UNIQUE,
    session             TEXT,
    time                DOUBLE PRECISION NOT NULL,
    created_at          BIGINT           NOT NULL,
    model_version       TEXT             NOT NULL,
    request             BYTEA            NOT NULL,
    response            BYTEA            NOT NULL,
    original            BYTEA,
    original_media_type TEXT
);

CREATE INDEX evaluations_by_session ON evaluations (session, time, seq)
    WHERE session IS NOT NULL;

ALTER TABLE evaluations ALTER COLUMN request SET STORAGE EXTERNAL;
ALTER TABLE evaluations ALTER COLUMN response SET STORAGE EXTERNAL;
ALTER TABLE evaluations ALTER COLUMN original SET STORAGE EXTERNAL;
