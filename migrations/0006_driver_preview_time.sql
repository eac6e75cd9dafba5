-- A driver profile's road-edge preview time T_p (issue 12), s, from its current fit:
-- `preview_time` NULL when the fit's logs cannot tell it (no road-edge demand in them),
-- with `preview_time_reason` saying why; snapshots and scenarios driven by the profile then
-- run with T_p = 0. Profiles fitted before this migration have NULL and no reason (their fit
-- assumed no preview).
ALTER TABLE drivers ADD COLUMN preview_time REAL;
ALTER TABLE drivers ADD COLUMN preview_time_reason TEXT;
