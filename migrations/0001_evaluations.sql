-- Stored snapshot evaluations.
--
-- `seq` (the rowid) is the insertion order: retention by count and the tie-break of the
-- session order. `id` is the public UUID, 16 bytes. `time` is the session time in seconds;
-- an evaluation posted without one is stored with +Infinity (SQLite REAL holds IEEE 754)
-- so the session index needs no NULL handling: those sort after every timed one, by `seq`.
-- `created_at` is milliseconds since the Unix epoch, UTC (retention by age).
-- `request` and `response` are the JSON bodies exactly as received and sent, raw-deflate
-- compressed (about a third of their size for typical snapshots).
CREATE TABLE evaluations (
    seq           INTEGER PRIMARY KEY,
    id            BLOB    NOT NULL UNIQUE,
    session       TEXT,
    time          REAL    NOT NULL,
    created_at    INTEGER NOT NULL,
    model_version TEXT    NOT NULL,
    request       BLOB    NOT NULL,
    response      BLOB    NOT NULL
);

CREATE INDEX evaluations_by_session ON evaluations (session, time, seq)
    WHERE session IS NOT NULL;

CREATE INDEX evaluations_by_created_at ON evaluations (created_at);
