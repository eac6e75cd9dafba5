-- A stored log's deflated samples in pieces of at most 1 MiB, in order, instead of one
-- blob in `driver_logs.samples`. Binding one blob copies it whole, and writing the row
-- builds a record as large again: a 1,000,000-row log is 49 MB deflated, so storing it in
-- one blob held about 100 MB beside the fit's own memory (docs/performance.md). A piece is
-- bound and written alone. The log's deflate stream is its pieces concatenated by `piece`;
-- a log stored in pieces has an empty `samples`, and logs stored before this migration keep
-- theirs whole (and no pieces). Deleting a log deletes its pieces by the cascade.
CREATE TABLE driver_log_pieces (
    log_seq INTEGER NOT NULL REFERENCES driver_logs (seq) ON DELETE CASCADE,
    piece   INTEGER NOT NULL,
    bytes   BLOB    NOT NULL,
    PRIMARY KEY (log_seq, piece)
);
