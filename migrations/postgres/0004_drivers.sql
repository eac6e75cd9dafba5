-- Driver profiles, their fits and the logs behind them on PostgreSQL: the SQLite tables of
-- migrations/0003, 0004 and 0006 in one (personal data: deleting a profile deletes its fits
-- and logs through the cascades).
--
-- `seq` is the insertion order (the listing's page token), `id` the public UUID text,
-- `created_at` Unix milliseconds. `result`, `series` and `samples` are raw-deflate
-- compressed already. A log's `samples` are `columns` little-endian f64 a row (8, or 11 with
-- the accelerations), row-major.
CREATE TABLE drivers (
    seq                     BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id                      TEXT   NOT NULL UNIQUE,
    name                    TEXT   NOT NULL,
    notes                   TEXT,
    created_at              BIGINT NOT NULL,
    sensitivity_gain        DOUBLE PRECISION,
    min_difficulty          DOUBLE PRECISION,
    max_steering_wheel_rate DOUBLE PRECISION,
    current_fit             TEXT,
    preview_time            DOUBLE PRECISION,
    preview_time_reason     TEXT
);

CREATE INDEX drivers_by_name ON drivers (name);

CREATE TABLE driver_fits (
    seq        BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    id         TEXT    NOT NULL UNIQUE,
    driver_id  TEXT    NOT NULL REFERENCES drivers (id) ON DELETE CASCADE,
    created_at BIGINT  NOT NULL,
    plausible  BOOLEAN NOT NULL,
    result     BYTEA   NOT NULL,
    series     BYTEA   NOT NULL
);

CREATE INDEX driver_fits_by_driver ON driver_fits (driver_id, seq);

CREATE TABLE driver_logs (
    seq         BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    fit_id      TEXT   NOT NULL REFERENCES driver_fits (id) ON DELETE CASCADE,
    position    BIGINT NOT NULL,
    rows        BIGINT NOT NULL,
    environment TEXT   NOT NULL,
    columns     BIGINT NOT NULL DEFAULT 8,
    samples     BYTEA  NOT NULL
);

CREATE INDEX driver_logs_by_fit ON driver_logs (fit_id);

ALTER TABLE driver_fits ALTER COLUMN result SET STORAGE EXTERNAL;
ALTER TABLE driver_fits ALTER COLUMN series SET STORAGE EXTERNAL;
ALTER TABLE driver_logs ALTER COLUMN samples SET STORAGE EXTERNAL;
