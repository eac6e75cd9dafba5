-- A stored log keeps the optional acceleration columns when the uploaded log had them
-- (nothing the fit used is lost): `columns` is the number of little-endian f64 per row in
-- `samples`, 8 (t, x, y, yaw, vx, vy, yaw_rate, steering_wheel_angle) or 11 (those, then
-- ax, ay, yaw_acceleration). Logs stored before this migration have 8.
ALTER TABLE driver_logs ADD COLUMN columns INTEGER NOT NULL DEFAULT 8;
