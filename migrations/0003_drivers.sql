-- Driver profiles, their fits and the logs the fits were computed from (personal data:
-- deleting a profile deletes its fits and logs through the cascades).
--
-- `seq` is the insertion order (the listing's order and page token); `id` the public UUID
-- text. A profile's current parameters are those of its latest plausible fit (NULL until
-- one exists; the service then reports the ideal driver's). `created_at` is milliseconds
-- since the Unix epoch, UTC. `result` and `series` are raw-deflate compressed JSON: the
-- fit's response body and the steering series the plot draws. A log row keeps the
-- environment spec as posted and the samples as eight little-endian f64 columns (t, x, y,
-- yaw, vx, vy, yaw_rate, steering_wheel_angle), row-major, deflated.
CREATE TABLE drivers (
    seq                     INTEGER PRIMARY KEY,
    id                      TEXT    NOT NULL UNIQUE,
    name                    TEXT    NOT NULL,
    notes                   TEXT,
    created_at              INTEGER NOT NULL,
    sensitivity_gain        REAL,
    min_difficulty          REAL,
    max_steering_wheel_rate REAL,
    current_fit             TEXT
);

CREATE INDEX drivers_by_name ON drivers (name);

CREATE TABLE driver_fits (
    seq        INTEGER PRIMARY KEY,
    id         TEXT    NOT NULL UNIQUE,
    driver_id  TEXT    NOT NULL REFERENCES drivers (id) ON DELETE CASCADE,
    created_at INTEGER NOT NULL,
    plausible  INTEGER NOT NULL,
    result     BLOB    NOT NULL,
    series     BLOB    NOT NULL
);

CREATE INDEX driver_fits_by_driver ON driver_fits (driver_id, seq);

CREATE TABLE driver_logs (
    seq         INTEGER PRIMARY KEY,
    fit_id      TEXT    NOT NULL REFERENCES driver_fits (id) ON DELETE CASCADE,
    position    INTEGER NOT NULL,
    rows        INTEGER NOT NULL,
    environment TEXT    NOT NULL,
    samples     BLOB    NOT NULL
);

CREATE INDEX driver_logs_by_fit ON driver_logs (fit_id);
