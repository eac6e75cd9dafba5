-- A stored log's deflated samples in pieces of at most 1 MiB, in order, as in the SQLite
-- schema's migration 0010: each piece is bound and sent alone, not the whole 49 MB of a
-- 1,000,000-row log in one parameter. The deflate stream is the pieces concatenated by
-- `piece`; `driver_logs.samples` is empty for a log stored in pieces, and logs stored before
-- keep theirs whole.
CREATE TABLE driver_log_pieces (
    log_seq BIGINT NOT NULL REFERENCES driver_logs (seq) ON DELETE CASCADE,
    piece   BIGINT NOT NULL,
    bytes   BYTEA  NOT NULL,
    PRIMARY KEY (log_seq, piece)
);

-- Deflated already: no second compression attempt by TOAST.
ALTER TABLE driver_log_pieces ALTER COLUMN bytes SET STORAGE EXTERNAL;
