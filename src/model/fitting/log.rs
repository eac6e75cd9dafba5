//! Driving logs: streaming CSV and JSON parsing into compact columns, validation, and the
//! resampling to the driver's sample time T_s that precedes the estimation of §4.2.
//!
//! A log holds eight `f64` columns (64 bytes a row): time `t` (s), centre-of-mass position `x`,
//! `y` (m), `yaw` (rad), centre-of-mass velocity `vx`, `vy` (m/s, world frame like every vector
//! of the model), `yaw_rate` (rad/s) and `steering_wheel_angle` (rad of steering wheel).
//!
//! Optionally three more, all or none: the centre-of-mass acceleration `ax`, `ay` (m/s²,
//! world frame) and `yaw_acceleration` (rad/s²). A simulator or an instrumented car logs
//! them; where they are present the fit evaluates the snapshots with them, and only a log
//! without them falls back on the bicycle model's acceleration (eqs. 20–21). A scenario
//! trace carries them, so a trace fits back to its driver exactly: the driver in the loop
//! saw the plant's acceleration, not the bicycle model's.

use std::fmt;
use std::io::{BufRead, Read};

use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Serialize};

/// One column of a log, in the order of [`Column::ALL`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Column {
    /// Time, s; strictly increasing.
    T,
    /// Centre-of-mass x, m.
    X,
    /// Centre-of-mass y, m.
    Y,
    /// Yaw, rad.
    Yaw,
    /// Centre-of-mass velocity along world x, m/s.
    Vx,
    /// Centre-of-mass velocity along world y, m/s.
    Vy,
    /// Yaw rate, rad/s.
    YawRate,
    /// Steering-wheel angle, rad (road-wheel angle × steering ratio).
    SteeringWheelAngle,
}

impl Column {
    /// Every column, in storage order.
    pub const ALL: [Column; 8] = [
        Column::T,
        Column::X,
        Column::Y,
        Column::Yaw,
        Column::Vx,
        Column::Vy,
        Column::YawRate,
        Column::SteeringWheelAngle,
    ];

    /// The column's name in CSV headers and JSON samples.
    pub fn name(self) -> &'static str {
        match self {
            Column::T => "t",
            Column::X => "x",
            Column::Y => "y",
            Column::Yaw => "yaw",
            Column::Vx => "vx",
            Column::Vy => "vy",
            Column::YawRate => "yaw_rate",
            Column::SteeringWheelAngle => "steering_wheel_angle",
        }
    }

    fn index(self) -> usize {
        self as usize
    }

    fn from_name(name: &[u8]) -> Option<Column> {
        Column::ALL
            .into_iter()
            .find(|c| c.name().as_bytes() == name)
    }
}

/// One row of a log (see the module documentation for units and frames).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LogSample {
    /// Time, s.
    pub t: f64,
    /// Centre-of-mass x, m.
    pub x: f64,
    /// Centre-of-mass y, m.
    pub y: f64,
    /// Yaw, rad.
    pub yaw: f64,
    /// Centre-of-mass velocity along world x, m/s.
    pub vx: f64,
    /// Centre-of-mass velocity along world y, m/s.
    pub vy: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Steering-wheel angle, rad.
    pub steering_wheel_angle: f64,
}

impl LogSample {
    fn from_values(v: [f64; 8]) -> Self {
        Self {
            t: v[0],
            x: v[1],
            y: v[2],
            yaw: v[3],
            vx: v[4],
            vy: v[5],
            yaw_rate: v[6],
            steering_wheel_angle: v[7],
        }
    }

    fn values(&self) -> [f64; 8] {
        [
            self.t,
            self.x,
            self.y,
            self.yaw,
            self.vx,
            self.vy,
            self.yaw_rate,
            self.steering_wheel_angle,
        ]
    }
}

/// The optional acceleration columns, in storage order: `ax`, `ay` (m/s², world frame) and
/// `yaw_acceleration` (rad/s²).
pub const ACCELERATION_COLUMNS: [&str; 3] = ["ax", "ay", "yaw_acceleration"];

fn acceleration_index(name: &[u8]) -> Option<usize> {
    ACCELERATION_COLUMNS
        .iter()
        .position(|c| c.as_bytes() == name)
}

/// A bad log: which data row (1-based) and column, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, thiserror::Error)]
pub struct LogError {
    /// 1-based data row (the header is not counted; JSON: index in `samples` + 1).
    pub row: Option<usize>,
    /// The column's name.
    pub column: Option<String>,
    /// JSON pointer to the offending value, for JSON logs (`/samples/12/t`).
    pub pointer: Option<String>,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if let Some(row) = self.row {
            write!(f, "row {row}: ")?;
        }
        if let Some(column) = &self.column {
            write!(f, "column `{column}`: ")?;
        }
        if let Some(pointer) = &self.pointer {
            write!(f, "at {pointer}: ")?;
        }
        f.write_str(&self.message)
    }
}

impl LogError {
    /// An error at a 1-based data row and a column (no pointer: the caller adds one for a
    /// JSON log).
    pub fn at(row: usize, column: &str, message: impl Into<String>) -> Self {
        Self {
            row: Some(row),
            column: Some(column.to_owned()),
            pointer: None,
            message: message.into(),
        }
    }

    fn whole(message: impl Into<String>) -> Self {
        Self {
            row: None,
            column: None,
            pointer: None,
            message: message.into(),
        }
    }
}

/// Where a value came from, for error messages.
#[derive(Clone, Copy)]
enum Origin {
    Csv,
    Json,
}

fn cell_error(origin: Origin, row: usize, column: Column, message: String) -> LogError {
    named_cell_error(origin, row, column.name(), message)
}

fn named_cell_error(origin: Origin, row: usize, name: &str, message: String) -> LogError {
    LogError {
        row: Some(row),
        column: Some(name.to_owned()),
        pointer: match origin {
            Origin::Csv => None,
            Origin::Json => Some(format!("/samples/{}/{name}", row - 1)),
        },
        message,
    }
}

/// A validated driving log in columns: at least one row, finite values, time strictly
/// increasing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Log {
    columns: [Vec<f64>; 8],
    /// `ax`, `ay`, `yaw_acceleration`, when the log has them (every row then has them).
    accelerations: Option<[Vec<f64>; 3]>,
}

impl Log {
    /// Build a log from rows, validating them like the parsers do (rows named 1-based).
    pub fn from_samples<I: IntoIterator<Item = LogSample>>(samples: I) -> Result<Self, LogError> {
        let mut log = Log::default();
        for (i, s) in samples.into_iter().enumerate() {
            log.push_checked(Origin::Csv, i + 1, s.values())?;
        }
        log.require_rows()?;
        Ok(log)
    }

    /// Build a log with the acceleration columns from rows and their `[ax, ay,
    /// yaw_acceleration]`, validated like the parsers do.
    pub fn from_samples_with_accelerations<I: IntoIterator<Item = (LogSample, [f64; 3])>>(
        samples: I,
    ) -> Result<Self, LogError> {
        let mut log = Log::default();
        for (i, (s, a)) in samples.into_iter().enumerate() {
            log.push_checked(Origin::Csv, i + 1, s.values())?;
            log.push_accelerations(Origin::Csv, i + 1, a.map(Some))?;
        }
        log.require_rows()?;
        Ok(log)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.columns[0].len()
    }

    /// Whether the log has no rows (never true for a parsed log).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// One column's values.
    pub fn column(&self, column: Column) -> &[f64] {
        &self.columns[column.index()]
    }

    /// The times, s.
    pub fn times(&self) -> &[f64] {
        self.column(Column::T)
    }

    /// The steering-wheel angles, rad.
    pub fn steering_wheel_angles(&self) -> &[f64] {
        self.column(Column::SteeringWheelAngle)
    }

    /// Row `i` (0-based). Panics if out of range, like slice indexing.
    pub fn sample(&self, i: usize) -> LogSample {
        let mut v = [0.0; 8];
        for (slot, col) in v.iter_mut().zip(&self.columns) {
            *slot = col[i];
        }
        LogSample::from_values(v)
    }

    /// Whether the log carries the optional acceleration columns.
    pub fn has_accelerations(&self) -> bool {
        self.accelerations.is_some()
    }

    /// Row `i`'s logged acceleration `[ax, ay, yaw_acceleration]` (m/s² world frame, rad/s²),
    /// when the log has the columns. Panics if out of range, like slice indexing.
    pub fn acceleration(&self, i: usize) -> Option<[f64; 3]> {
        // A resampled log may hold NaN where the differentiator had too few rows: none there.
        self.accelerations
            .as_ref()
            .map(|a| [a[0][i], a[1][i], a[2][i]])
            .filter(|a| a.iter().all(|v| v.is_finite()))
    }

    /// The log with its steering-wheel angles replaced by `angles` (one per row), the other
    /// columns (the accelerations included) copied at their exact size; an error when the
    /// length differs or a value is not finite.
    pub fn with_steering_wheel_angles(&self, angles: Vec<f64>) -> Result<Log, LogError> {
        if angles.len() != self.len() {
            return Err(LogError::whole(format!(
                "{} steering-wheel angles for {} rows",
                angles.len(),
                self.len()
            )));
        }
        if let Some(i) = angles.iter().position(|a| !a.is_finite()) {
            return Err(cell_error(
                Origin::Csv,
                i + 1,
                Column::SteeringWheelAngle,
                format!("value {} is not finite", angles[i]),
            ));
        }
        let mut columns: [Vec<f64>; 8] = Default::default();
        for (i, (out, col)) in columns.iter_mut().zip(&self.columns).enumerate() {
            if i != Column::SteeringWheelAngle.index() {
                *out = col.clone();
            }
        }
        columns[Column::SteeringWheelAngle.index()] = angles;
        Ok(Log {
            columns,
            accelerations: self.accelerations.clone(),
        })
    }

    /// Time span t_last − t_first, s.
    pub fn duration(&self) -> f64 {
        match (self.times().first(), self.times().last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    fn push_checked(&mut self, origin: Origin, row: usize, v: [f64; 8]) -> Result<(), LogError> {
        for column in Column::ALL {
            let value = v[column.index()];
            if !value.is_finite() {
                return Err(cell_error(
                    origin,
                    row,
                    column,
                    format!("value {value} is not finite"),
                ));
            }
        }
        let wheel = v[Column::SteeringWheelAngle.index()];
        if wheel.abs() > MAX_STEERING_WHEEL_ANGLE {
            return Err(cell_error(
                origin,
                row,
                Column::SteeringWheelAngle,
                format!(
                    "{wheel} rad is more than three turns of the steering wheel from centre \
                     ({MAX_STEERING_WHEEL_ANGLE:.2} rad), beyond any car's lock: the column is \
                     in radians (as degrees it would be {:.4} rad)",
                    wheel.to_radians()
                ),
            ));
        }
        if let Some(&previous) = self.columns[0].last()
            && v[0] <= previous
        {
            return Err(cell_error(
                origin,
                row,
                Column::T,
                format!(
                    "time {} s does not increase (previous row: {previous} s)",
                    v[0]
                ),
            ));
        }
        for (col, value) in self.columns.iter_mut().zip(v) {
            col.push(value);
        }
        Ok(())
    }

    /// Append one row's optional accelerations: the first row decides whether the log has
    /// them; every later row must agree (all three or none, like the first).
    fn push_accelerations(
        &mut self,
        origin: Origin,
        row: usize,
        values: [Option<f64>; 3],
    ) -> Result<(), LogError> {
        let present = values.iter().filter(|v| v.is_some()).count();
        let expected = match (row, &self.accelerations) {
            (1, _) => present > 0,
            (_, Some(_)) => true,
            (_, None) => false,
        };
        if present != 0 && present != 3 || (present == 3) != expected {
            let missing = ACCELERATION_COLUMNS
                .iter()
                .zip(&values)
                .find(|(_, v)| v.is_none() == expected)
                .map_or(ACCELERATION_COLUMNS[0], |(c, _)| *c);
            return Err(named_cell_error(
                origin,
                row,
                missing,
                "ax, ay and yaw_acceleration are optional but come together, in every row or \
                 in none"
                    .to_owned(),
            ));
        }
        for (name, value) in ACCELERATION_COLUMNS.iter().zip(values.iter().flatten()) {
            if !value.is_finite() {
                return Err(named_cell_error(
                    origin,
                    row,
                    name,
                    format!("value {value} is not finite"),
                ));
            }
        }
        if present == 3 {
            let cols = self
                .accelerations
                .get_or_insert_with(|| [Vec::new(), Vec::new(), Vec::new()]);
            for (col, value) in cols.iter_mut().zip(values.iter().flatten()) {
                col.push(*value);
            }
        }
        Ok(())
    }

    fn require_rows(&self) -> Result<(), LogError> {
        if self.is_empty() {
            Err(LogError::whole("the log has no samples"))
        } else {
            Ok(())
        }
    }

    /// Parse a CSV log with a header row naming at least the eight columns (others are
    /// ignored), streaming from `reader`: one reused record, no allocation per row beyond the
    /// columns' growth. More than `max_rows` data rows is an error.
    ///
    /// The separator is read from the header line ([`CsvDialect::of_header`]): a comma, or a
    /// semicolon or a tab as spreadsheets in locales with a decimal comma write them, in
    /// which case a number may be written with a decimal comma (`0,25`).
    pub fn from_csv<R: Read>(reader: R, max_rows: usize) -> Result<Self, LogError> {
        let mut reader = std::io::BufReader::new(reader);
        let mut header_line = Vec::new();
        reader
            .by_ref()
            .take(MAX_CSV_HEADER_BYTES)
            .read_until(b'\n', &mut header_line)
            .map_err(|e| LogError::whole(format!("cannot read the CSV header: {e}")))?;
        let dialect = CsvDialect::of_header(&header_line);
        let mut csv = csv::ReaderBuilder::new()
            .has_headers(true)
            .delimiter(dialect.delimiter)
            .trim(csv::Trim::All)
            .from_reader(std::io::Cursor::new(header_line).chain(reader));
        let headers = csv
            .byte_headers()
            .map_err(|e| LogError::whole(format!("cannot read the CSV header: {e}")))?
            .clone();
        let parse_cell = |cell: &[u8]| parse_cell(cell, dialect.decimal_comma);
        let mut index = [usize::MAX; 8];
        for (i, name) in headers.iter().enumerate() {
            if let Some(c) = Column::from_name(name)
                && index[c.index()] == usize::MAX
            {
                index[c.index()] = i;
            }
        }
        for column in Column::ALL {
            if index[column.index()] == usize::MAX {
                let message = if headers.len() == 1 {
                    "missing column in the CSV header (it reads as a single column: columns \
                     are separated by commas, semicolons or tabs)"
                } else {
                    "missing column in the CSV header"
                };
                return Err(LogError {
                    row: None,
                    column: Some(column.name().to_owned()),
                    pointer: None,
                    message: message.to_owned(),
                });
            }
        }
        let mut accel_index = [usize::MAX; 3];
        for (i, name) in headers.iter().enumerate() {
            if let Some(a) = acceleration_index(name)
                && accel_index[a] == usize::MAX
            {
                accel_index[a] = i;
            }
        }
        let accel_count = accel_index.iter().filter(|i| **i != usize::MAX).count();
        if accel_count != 0 && accel_count != 3 {
            let missing = ACCELERATION_COLUMNS
                .iter()
                .zip(accel_index)
                .find(|(_, i)| *i == usize::MAX)
                .map_or(ACCELERATION_COLUMNS[0], |(c, _)| *c);
            return Err(LogError {
                row: None,
                column: Some(missing.to_owned()),
                pointer: None,
                message: "missing column in the CSV header: ax, ay and yaw_acceleration are \
                          optional but come together"
                    .to_owned(),
            });
        }
        let mut log = Log::default();
        let mut record = csv::ByteRecord::new();
        let mut row = 0usize;
        loop {
            match csv.read_byte_record(&mut record) {
                Ok(false) => break,
                Ok(true) => {}
                Err(e) => {
                    return Err(LogError {
                        row: Some(row + 1),
                        column: None,
                        pointer: None,
                        message: format!("malformed CSV: {e}"),
                    });
                }
            }
            row += 1;
            if row > max_rows {
                return Err(LogError {
                    row: Some(row),
                    column: None,
                    pointer: None,
                    message: format!("the log exceeds the limit of {max_rows} rows"),
                });
            }
            let mut v = [0.0; 8];
            for column in Column::ALL {
                let cell = record.get(index[column.index()]).unwrap_or(b"");
                v[column.index()] = parse_cell(cell).ok_or_else(|| {
                    cell_error(
                        Origin::Csv,
                        row,
                        column,
                        format!("`{}` is not a number", String::from_utf8_lossy(cell)),
                    )
                })?;
            }
            log.push_checked(Origin::Csv, row, v)?;
            if accel_count == 3 {
                let mut a = [None; 3];
                for (slot, (&i, name)) in a
                    .iter_mut()
                    .zip(accel_index.iter().zip(ACCELERATION_COLUMNS))
                {
                    let cell = record.get(i).unwrap_or(b"");
                    *slot = Some(parse_cell(cell).ok_or_else(|| {
                        named_cell_error(
                            Origin::Csv,
                            row,
                            name,
                            format!("`{}` is not a number", String::from_utf8_lossy(cell)),
                        )
                    })?);
                }
                log.push_accelerations(Origin::Csv, row, a)?;
            }
        }
        log.require_rows()?;
        Ok(log)
    }

    /// Parse a JSON log `{"samples": [{"t": …, "x": …, …}, …], …}` streaming from `reader`
    /// (other keys, such as `environment`, and other fields of a sample are skipped). Errors
    /// name the row and column and give the JSON pointer of the value.
    pub fn from_json<R: Read>(reader: R, max_rows: usize) -> Result<Self, LogError> {
        let mut log = Log::default();
        let mut error = None;
        let mut found = false;
        let result = {
            let mut de = serde_json::Deserializer::from_reader(std::io::BufReader::new(reader));
            let seed = RootSeed {
                ctx: Ctx {
                    log: &mut log,
                    error: &mut error,
                    max_rows,
                },
                found: &mut found,
            };
            seed.deserialize(&mut de).and_then(|()| de.end())
        };
        if let Some(e) = error {
            return Err(e);
        }
        if let Err(e) = result {
            return Err(LogError::whole(format!("malformed JSON log: {e}")));
        }
        if !found {
            return Err(LogError {
                row: None,
                column: None,
                pointer: Some("/samples".to_owned()),
                message: "missing `samples` array".to_owned(),
            });
        }
        log.require_rows()?;
        Ok(log)
    }

    /// The log linearly interpolated on the grid t₀ + k·T_s up to its last time (§4.2 needs
    /// differences at the driver's own step). Yaw is unwrapped first, so the result's yaw is
    /// continuous. A log shorter than T_s comes back with its first row only.
    pub fn resample(&self, sample_time: f64) -> Log {
        self.resample_shifted(sample_time, false)
    }

    /// [`Log::resample`] of this log with each row's steering-wheel angle replaced by the
    /// previous row's (the first row keeps its own), without building that log: the same
    /// values bit for bit (the same times, hence the same interpolation weights, applied to
    /// the same angles), for logs whose rows hold the command made from the angle before.
    pub fn resample_command_aligned(&self, sample_time: f64) -> Log {
        self.resample_shifted(sample_time, true)
    }

    /// The log on the driver's grid t₀ + k·T_s as the fit reads it (see
    /// [`super::prepare`]): the positions, velocities and yaw interpolated linearly, the
    /// angle in effect at each grid point read as `timing` says, and the accelerations at
    /// the end of the driver step held before each grid point: the log's own where it has
    /// them ([`super::prepare::held_value`], linear interpolation for a log at the driver's
    /// rate), else (with `differentiate`) the local-polynomial derivative of its velocities
    /// and yaw rate over the same step's rows
    /// ([`super::prepare::differentiated_acceleration`]); none where the log is too short
    /// for it (the bicycle model's then).
    pub fn resample_for_fit(
        &self,
        sample_time: f64,
        timing: super::prepare::SteeringTiming,
        differentiate: bool,
    ) -> Log {
        use super::prepare::{HeldPieces, differentiated_acceleration, held_value};
        let mut out = self.resample_shifted(sample_time, false);
        let m = out.len();
        if m == 0 {
            return out;
        }
        let grid = out.columns[Column::T.index()].clone();
        out.columns[Column::SteeringWheelAngle.index()] = self.grid_angles(&grid, timing);
        let t = self.times();
        let mut pieces = HeldPieces::default();
        if let (Some(src), Some(dst)) = (&self.accelerations, &mut out.accelerations) {
            for (k, w) in grid.windows(2).enumerate() {
                let piece = pieces.piece(t, w[0], w[1]);
                for (s, d) in src.iter().zip(dst.iter_mut()) {
                    if let Some(v) = held_value(t, s, piece.clone(), w[1]) {
                        d[k + 1] = v;
                    }
                }
            }
        } else if differentiate {
            let mut cols = [
                Vec::with_capacity(m),
                Vec::with_capacity(m),
                Vec::with_capacity(m),
            ];
            for (k, &tk) in grid.iter().enumerate() {
                let from = if k == 0 { tk } else { grid[k - 1] };
                let piece = pieces.piece(t, from, tk);
                let a =
                    differentiated_acceleration(self, piece, k == 0, tk).unwrap_or([f64::NAN; 3]);
                for (c, v) in cols.iter_mut().zip(a) {
                    c.push(v);
                }
            }
            out.accelerations = Some(cols);
        }
        out
    }

    /// The steering-wheel angle in effect at each time of `grid` (increasing, spaced by the
    /// driver's T_s, starting at the log's first row) under `timing`: the first row's at
    /// grid point 0; at grid point k the mean of the rows strictly inside the step
    /// (grid[k−1], grid[k]), a quarter of the log's step clear of both ends, or, without such
    /// a row, the row holding on the step's midpoint (see [`super::prepare`]).
    pub fn grid_angles(&self, grid: &[f64], timing: super::prepare::SteeringTiming) -> Vec<f64> {
        use super::prepare::{SteeringTiming, typical_step};
        let t = self.times();
        let swa = self.steering_wheel_angles();
        let n = t.len();
        let mut angles = Vec::with_capacity(grid.len());
        if n == 0 || grid.is_empty() {
            return angles;
        }
        angles.push(swa[0]);
        let margin = 0.25 * typical_step(self);
        // Rows strictly inside the shrunk step (a, b) are t[j..i]; j and i only move on.
        let (mut j, mut i) = (0usize, 0usize);
        for w in grid.windows(2) {
            let (lo, hi) = (w[0], w[1]);
            let (a, b) = (lo + margin, hi - margin);
            while j < n && t[j] <= a {
                j += 1;
            }
            i = i.max(j);
            while i < n && t[i] < b {
                i += 1;
            }
            angles.push(if i > j {
                // The mean, exact when the rows agree (a held angle without noise).
                let first = swa[j];
                let sum: f64 = swa[j + 1..i].iter().map(|v| v - first).sum();
                first + sum / (i - j) as f64
            } else {
                let mid = 0.5 * (lo + hi);
                match timing {
                    SteeringTiming::Measured => swa[t.partition_point(|&x| x < mid).min(n - 1)],
                    SteeringTiming::Commanded => {
                        swa[t.partition_point(|&x| x <= mid).saturating_sub(1)]
                    }
                }
            });
        }
        angles
    }

    /// The driver's grid t₀ + k·T_s over the log, as [`Log::resample`] lays it.
    pub fn grid(&self, sample_time: f64) -> Vec<f64> {
        let t = self.times();
        let n = t.len();
        if n == 0 || sample_time.is_nan() || sample_time <= 0.0 {
            return Vec::new();
        }
        let t0 = t[0];
        let span = t[n - 1] - t0;
        let steps = ((span / sample_time) * (1.0 + 1e-12) + 1e-9).floor() as usize;
        (0..=steps)
            .map(|k| (t0 + k as f64 * sample_time).min(t[n - 1]))
            .collect()
    }

    /// [`Log::resample`], reading the steering-wheel angle of row i at row i − 1 when
    /// `shift_angles`.
    fn resample_shifted(&self, sample_time: f64, shift_angles: bool) -> Log {
        let n = self.len();
        let mut out = Log::default();
        if n == 0 || sample_time.is_nan() || sample_time <= 0.0 {
            return out;
        }
        let t = self.times();
        let yaw = unwrap(self.column(Column::Yaw));
        let t0 = t[0];
        let span = t[n - 1] - t0;
        // A relative tolerance so that a grid point landing on the last time by rounding is
        // kept.
        let steps = ((span / sample_time) * (1.0 + 1e-12) + 1e-9).floor() as usize;
        for col in &mut out.columns {
            col.reserve(steps + 1);
        }
        if self.accelerations.is_some() {
            out.accelerations = Some([
                Vec::with_capacity(steps + 1),
                Vec::with_capacity(steps + 1),
                Vec::with_capacity(steps + 1),
            ]);
        }
        let mut j = 0usize;
        for k in 0..=steps {
            let tk = (t0 + k as f64 * sample_time).min(t[n - 1]);
            while j + 2 < n && t[j + 1] < tk {
                j += 1;
            }
            let (a, b) = if n == 1 { (0, 0) } else { (j, j + 1) };
            let w = if a == b {
                0.0
            } else {
                ((tk - t[a]) / (t[b] - t[a])).clamp(0.0, 1.0)
            };
            for (ci, col) in out.columns.iter_mut().enumerate() {
                let src: &[f64] = if ci == Column::Yaw.index() {
                    &yaw
                } else {
                    &self.columns[ci]
                };
                let (va, vb) = if shift_angles && ci == Column::SteeringWheelAngle.index() {
                    (src[a.saturating_sub(1)], src[b.saturating_sub(1)])
                } else {
                    (src[a], src[b])
                };
                let value = if ci == 0 { tk } else { va + w * (vb - va) };
                col.push(value);
            }
            if let (Some(src), Some(dst)) = (&self.accelerations, &mut out.accelerations) {
                for (s, d) in src.iter().zip(dst.iter_mut()) {
                    d.push(s[a] + w * (s[b] - s[a]));
                }
            }
        }
        out
    }
}

/// The angle equal to `a` modulo 2π in [−π, π), rad.
pub(crate) fn wrap_angle(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
}

/// Unwrap an angle series: steps larger than π are taken the short way round.
pub(crate) fn unwrap(angles: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(angles.len());
    let mut acc = 0.0;
    for (i, &a) in angles.iter().enumerate() {
        if i == 0 {
            acc = a;
        } else {
            let d = a - angles[i - 1];
            acc += wrap_angle(d);
        }
        out.push(acc);
    }
    out
}

/// A CSV cell as a number; with `decimal_comma`, a cell with one comma and no point is read
/// with the comma as the decimal separator (`-0,25`).
fn parse_cell(cell: &[u8], decimal_comma: bool) -> Option<f64> {
    let text = std::str::from_utf8(cell).ok()?.trim();
    match text.parse::<f64>() {
        Ok(v) => Some(v),
        Err(_) if decimal_comma && !text.contains('.') && text.matches(',').count() == 1 => {
            // The comma replaced in a copy on the stack: no allocation a cell.
            let mut buffer = [0u8; 64];
            let bytes = text.as_bytes();
            let copy = buffer.get_mut(..bytes.len())?;
            for (c, b) in copy.iter_mut().zip(bytes) {
                *c = if *b == b',' { b'.' } else { *b };
            }
            std::str::from_utf8(copy).ok()?.parse::<f64>().ok()
        }
        Err(_) => None,
    }
}

/// Largest |steering_wheel_angle| a log may hold, rad: three turns of the wheel from centre
/// (1080°). Passenger cars lock at one and a half to two turns, trucks at about three; a
/// larger value is a column in degrees (or another unit), which the fit would read as a
/// driver steering 57 times as much.
pub const MAX_STEERING_WHEEL_ANGLE: f64 = 6.0 * std::f64::consts::PI;

/// Longest CSV header line read when looking for its separator, bytes.
const MAX_CSV_HEADER_BYTES: u64 = 64 * 1024;

/// How a CSV log separates its columns, read from its header line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct CsvDialect {
    delimiter: u8,
    /// Numbers may be written with a decimal comma (any separator but the comma).
    decimal_comma: bool,
}

impl CsvDialect {
    /// The separator among comma, semicolon and tab under which the header names the most
    /// of the log's columns (the eight required and the three optional accelerations); the
    /// comma on a tie, so a header that names none reads as before, and its error names the
    /// first missing column.
    fn of_header(line: &[u8]) -> Self {
        let line = line.strip_prefix(b"\xef\xbb\xbf").unwrap_or(line);
        let known = |delimiter: u8| {
            line.split(|b| *b == delimiter)
                .map(|name| {
                    let name = name.trim_ascii();
                    let name = name.strip_prefix(b"\"").unwrap_or(name);
                    name.strip_suffix(b"\"").unwrap_or(name)
                })
                .filter(|name| {
                    Column::from_name(name).is_some() || acceleration_index(name).is_some()
                })
                .count()
        };
        let delimiter = [b';', b'\t']
            .into_iter()
            .fold((b',', known(b',')), |best, d| {
                let n = known(d);
                if n > best.1 { (d, n) } else { best }
            })
            .0;
        Self {
            delimiter,
            decimal_comma: delimiter != b',',
        }
    }
}

// ---- JSON: a DeserializeSeed chain that writes straight into the columns. Errors found while
// visiting are stored in `Ctx::error` (with row, column and pointer) and the visit is aborted
// with a generic serde error, which the caller then replaces by the stored one.

struct Ctx<'a> {
    log: &'a mut Log,
    error: &'a mut Option<LogError>,
    max_rows: usize,
}

/// A JSON `samples` array deserialized straight into `log`'s columns, for a caller that
/// reads a larger document (a fit request holding environments and options beside the
/// samples) in one streaming pass. A bad row stores its error (row, column and a pointer
/// relative to the log, `/samples/12/t`) in `error` and aborts the deserialization with a
/// generic serde error, which the caller replaces by the stored one. Validation is that of
/// [`Log::from_json`]; [`Log::check_has_rows`] afterwards.
pub struct JsonSamples<'a> {
    /// The log written into.
    pub log: &'a mut Log,
    /// Where a bad row's error goes.
    pub error: &'a mut Option<LogError>,
    /// Most rows.
    pub max_rows: usize,
}

impl<'de> DeserializeSeed<'de> for JsonSamples<'_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        SamplesSeed(Ctx {
            log: self.log,
            error: self.error,
            max_rows: self.max_rows,
        })
        .deserialize(d)
    }
}

impl Log {
    /// An error when the log has no rows (the parsers' last check).
    pub fn check_has_rows(&self) -> Result<(), LogError> {
        self.require_rows()
    }
}

struct RootSeed<'a> {
    ctx: Ctx<'a>,
    found: &'a mut bool,
}

impl<'de> DeserializeSeed<'de> for RootSeed<'_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for RootSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an object with a `samples` array")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<(), A::Error> {
        let RootSeed { ctx, found } = self;
        let mut ctx = Some(ctx);
        while let Some(key) = map.next_key::<RootKey>()? {
            match (key, ctx.take()) {
                (RootKey::Samples, Some(c)) => {
                    *found = true;
                    map.next_value_seed(SamplesSeed(c))?;
                }
                (RootKey::Samples, None) => {
                    return Err(de::Error::custom("duplicate `samples`"));
                }
                (RootKey::Other, c) => {
                    ctx = c;
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        Ok(())
    }
}

enum RootKey {
    Samples,
    Other,
}

impl<'de> Deserialize<'de> for RootKey {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = RootKey;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a key")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<RootKey, E> {
                Ok(if s == "samples" {
                    RootKey::Samples
                } else {
                    RootKey::Other
                })
            }
        }
        d.deserialize_identifier(V)
    }
}

struct SamplesSeed<'a>(Ctx<'a>);

impl<'de> DeserializeSeed<'de> for SamplesSeed<'_> {
    type Value = ();
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for SamplesSeed<'_> {
    type Value = ();
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("an array of samples")
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<(), A::Error> {
        let ctx = self.0;
        let mut row = 0usize;
        loop {
            if row >= ctx.max_rows {
                // One element more than the limit is an error; exactly the limit is fine.
                let more = seq.next_element::<IgnoredAny>()?;
                if more.is_some() {
                    *ctx.error = Some(LogError {
                        row: Some(row + 1),
                        column: None,
                        pointer: Some(format!("/samples/{row}")),
                        message: format!("the log exceeds the limit of {} rows", ctx.max_rows),
                    });
                    return Err(de::Error::custom("row limit"));
                }
                return Ok(());
            }
            let seed = SampleSeed { row: row + 1 };
            match seq.next_element_seed(seed) {
                Ok(None) => return Ok(()),
                Ok(Some(Ok((values, accelerations)))) => {
                    let pushed = ctx
                        .log
                        .push_checked(Origin::Json, row + 1, values)
                        .and_then(|()| {
                            ctx.log
                                .push_accelerations(Origin::Json, row + 1, accelerations)
                        });
                    if let Err(e) = pushed {
                        *ctx.error = Some(e);
                        return Err(de::Error::custom("invalid sample"));
                    }
                }
                Ok(Some(Err(e))) => {
                    *ctx.error = Some(e);
                    return Err(de::Error::custom("invalid sample"));
                }
                Err(e) => return Err(e),
            }
            row += 1;
        }
    }
}

struct SampleSeed {
    row: usize,
}

/// One JSON sample: the eight required values and the optional accelerations.
type SampleValues = ([f64; 8], [Option<f64>; 3]);

impl<'de> DeserializeSeed<'de> for SampleSeed {
    type Value = Result<SampleValues, LogError>;
    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de> Visitor<'de> for SampleSeed {
    type Value = Result<SampleValues, LogError>;
    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a sample object")
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
        let mut values = [f64::NAN; 8];
        let mut seen = [false; 8];
        let mut accelerations = [None; 3];
        let mut first_error = None;
        while let Some(key) = map.next_key::<SampleKey>()? {
            match key {
                SampleKey::Known(column) => {
                    let value = map.next_value::<serde_json::Value>()?;
                    match value.as_f64() {
                        Some(v) => values[column.index()] = v,
                        None => {
                            first_error.get_or_insert_with(|| {
                                cell_error(
                                    Origin::Json,
                                    self.row,
                                    column,
                                    format!("`{value}` is not a number"),
                                )
                            });
                        }
                    }
                    seen[column.index()] = true;
                }
                SampleKey::Acceleration(i) => {
                    let value = map.next_value::<serde_json::Value>()?;
                    match value.as_f64() {
                        Some(v) => accelerations[i] = Some(v),
                        None => {
                            first_error.get_or_insert_with(|| {
                                named_cell_error(
                                    Origin::Json,
                                    self.row,
                                    ACCELERATION_COLUMNS[i],
                                    format!("`{value}` is not a number"),
                                )
                            });
                        }
                    }
                }
                SampleKey::Other => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        if let Some(e) = first_error {
            return Ok(Err(e));
        }
        for column in Column::ALL {
            if !seen[column.index()] {
                return Ok(Err(cell_error(
                    Origin::Json,
                    self.row,
                    column,
                    "missing value".to_owned(),
                )));
            }
        }
        Ok(Ok((values, accelerations)))
    }
    fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
        Ok(Err(LogError {
            row: Some(self.row),
            column: None,
            pointer: Some(format!("/samples/{}", self.row - 1)),
            message: "a sample is null, not an object".to_owned(),
        }))
    }
}

enum SampleKey {
    Known(Column),
    Acceleration(usize),
    Other,
}

impl<'de> Deserialize<'de> for SampleKey {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = SampleKey;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a key")
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<SampleKey, E> {
                Ok(match Column::from_name(s.as_bytes()) {
                    Some(c) => SampleKey::Known(c),
                    None => acceleration_index(s.as_bytes())
                        .map_or(SampleKey::Other, SampleKey::Acceleration),
                })
            }
        }
        d.deserialize_identifier(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle\n";

    #[test]
    fn replacing_the_angles_keeps_the_other_columns_and_checks_the_new_ones() {
        let csv = format!("{HEADER}0,1,2,0.1,5,0,0.01,0.2\n0.5,3,2,0.1,5,0,0.01,-0.4\n");
        let log = Log::from_csv(csv.as_bytes(), 10).expect("valid");
        let moved = log
            .with_steering_wheel_angles(vec![0.7, 0.8])
            .expect("valid angles");
        let expected = Log::from_samples((0..2).map(|i| LogSample {
            steering_wheel_angle: [0.7, 0.8][i],
            ..log.sample(i)
        }))
        .expect("valid");
        assert_eq!(moved, expected);
        assert!(log.with_steering_wheel_angles(vec![0.1]).is_err());
        let e = log
            .with_steering_wheel_angles(vec![0.1, f64::NAN])
            .expect_err("NaN");
        assert_eq!(e.row, Some(2));
        assert_eq!(e.column.as_deref(), Some("steering_wheel_angle"));
    }

    #[test]
    fn command_aligned_resampling_is_the_resampling_of_the_shifted_log() {
        // Irregular times, angles that wrap in yaw, a grid that does not divide the span.
        let rows: Vec<LogSample> = (0..200)
            .map(|i| {
                let f = i as f64;
                LogSample {
                    t: 0.013 * f + 0.002 * (f * 0.7).sin(),
                    x: 2.0 * f,
                    y: 0.3 * (f * 0.05).sin(),
                    yaw: (3.0 + 0.01 * f).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI,
                    vx: 10.0 + 0.01 * f,
                    vy: 0.1 * (f * 0.2).cos(),
                    yaw_rate: 0.01 * (f * 0.3).sin(),
                    steering_wheel_angle: 0.5 * (f * 0.11).sin() + 0.01 * f,
                }
            })
            .collect();
        let log = Log::from_samples(rows).expect("valid");
        let swa = log.steering_wheel_angles();
        let shifted = log
            .with_steering_wheel_angles((0..log.len()).map(|i| swa[i.saturating_sub(1)]).collect())
            .expect("valid");
        for ts in [1.0 / 24.0, 0.01, 0.013, 0.5, 1.0] {
            let direct = log.resample_command_aligned(ts);
            assert_eq!(direct, shifted.resample(ts), "T_s = {ts}");
            assert_ne!(direct, log.resample(ts), "T_s = {ts}: the angles moved");
        }
    }

    #[test]
    fn unwrap_crosses_pi() {
        let u = unwrap(&[3.0, -3.0, -2.9]);
        assert!((u[1] - (-3.0 + std::f64::consts::TAU)).abs() < 1e-12);
        assert!((u[2] - (-2.9 + std::f64::consts::TAU)).abs() < 1e-12);
    }

    #[test]
    fn the_fit_reads_logged_accelerations_at_the_end_of_the_held_step() {
        // 100 Hz rows whose ax is a line on each driver step with a new slope at each
        // step (continuous, bent at t_k, as a plant's under a held angle): at grid point k
        // the fit reads the value the step held before ends on, which interpolating
        // across t_k (the row after it is under the next slope) misses.
        let ts = 1.0 / 24.0;
        let slope = |k: usize| if k % 2 == 0 { 1.0 } else { -3.0 };
        let ax = |t: f64| {
            let k = (t / ts).floor() as usize;
            (0..k).map(|j| slope(j) * ts).sum::<f64>() + slope(k) * (t - k as f64 * ts)
        };
        let log = Log::from_samples_with_accelerations((0..60).map(|i| {
            let t = 0.01 * i as f64;
            let sample = LogSample {
                t,
                x: 10.0 * t,
                y: 0.0,
                yaw: 0.0,
                vx: 10.0,
                vy: 0.0,
                yaw_rate: 0.0,
                steering_wheel_angle: 0.0,
            };
            (sample, [ax(t), 0.0, 0.0])
        }))
        .expect("valid");
        let fit = log.resample_for_fit(ts, super::super::prepare::SteeringTiming::Measured, false);
        let plain = log.resample(ts);
        for k in 1..13 {
            let end_of_held = (0..k).map(|j| slope(j) * ts).sum::<f64>();
            let a = fit.acceleration(k).expect("logged")[0];
            assert!(
                (a - end_of_held).abs() < 1e-9,
                "k {k}: {a} vs {end_of_held}"
            );
            let lin = plain.acceleration(k).expect("logged")[0];
            if k % 6 != 0 {
                // Off the rows (t_k a multiple of 0.25 s lies on one), interpolation bends.
                assert!((lin - end_of_held).abs() > 1e-4, "k {k}: {lin}");
            }
        }
        assert_eq!(fit.acceleration(0), plain.acceleration(0));
    }

    #[test]
    fn accelerations_are_optional_all_or_none_and_resampled() {
        let text = "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle,ay,ax,yaw_acceleration\n\
                    0,0,0,0,10,0,0,0,1.0,-2.0,0.5\n\
                    1,10,0,0,10,0,0,0,3.0,-4.0,1.5\n";
        let log = Log::from_csv(text.as_bytes(), 10).expect("valid log");
        assert!(log.has_accelerations());
        assert_eq!(log.acceleration(1), Some([-4.0, 3.0, 1.5]));
        let r = log.resample(0.25);
        assert_eq!(r.len(), 5);
        let mid = r.acceleration(2).expect("kept by the resampling");
        assert!((mid[0] + 3.0).abs() < 1e-12 && (mid[1] - 2.0).abs() < 1e-12);
        assert!((mid[2] - 1.0).abs() < 1e-12);
        let swapped = r
            .with_steering_wheel_angles(vec![0.1; 5])
            .expect("one finite angle per row");
        assert_eq!(swapped.acceleration(2), r.acceleration(2));
        assert_eq!(swapped.steering_wheel_angles(), &[0.1; 5]);
        // Without the columns: none, and the plain header still parses.
        let plain = format!("{HEADER}0,0,0,0,10,0,0,0\n");
        let log = Log::from_csv(plain.as_bytes(), 10).expect("valid log");
        assert!(!log.has_accelerations() && log.acceleration(0).is_none());
        // Two of the three: the header error names the missing one.
        let partial = "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle,ax,ay\n0,0,0,0,1,0,0,0,0,0\n";
        let e = Log::from_csv(partial.as_bytes(), 10).expect_err("partial accelerations");
        assert_eq!(e.column.as_deref(), Some("yaw_acceleration"));
        // A bad value names its row and column.
        let bad = "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle,ax,ay,yaw_acceleration\n\
                   0,0,0,0,1,0,0,0,0,0,0\n0.1,0,0,0,1,0,0,0,0,nan,0\n";
        let e = Log::from_csv(bad.as_bytes(), 10).expect_err("NaN acceleration");
        assert_eq!((e.row, e.column.as_deref()), (Some(2), Some("ay")));
    }

    #[test]
    fn json_accelerations_must_be_in_every_row_or_none() {
        let row = |t: f64, acc: &str| {
            format!(
                r#"{{"t":{t},"x":0,"y":0,"yaw":0,"vx":1,"vy":0,"yaw_rate":0,"steering_wheel_angle":0{acc}}}"#
            )
        };
        let all = r#","ax":1,"ay":2,"yaw_acceleration":3"#;
        let text = format!(r#"{{"samples":[{},{}]}}"#, row(0.0, all), row(0.1, all));
        let log = Log::from_json(text.as_bytes(), 10).expect("valid log");
        assert_eq!(log.acceleration(1), Some([1.0, 2.0, 3.0]));
        let text = format!(r#"{{"samples":[{},{}]}}"#, row(0.0, ""), row(0.1, all));
        let e = Log::from_json(text.as_bytes(), 10).expect_err("accelerations appear late");
        assert_eq!(e.row, Some(2));
        assert_eq!(e.pointer.as_deref(), Some("/samples/1/ax"));
        let text = format!(
            r#"{{"samples":[{},{}]}}"#,
            row(0.0, all),
            row(0.1, r#","ax":1"#)
        );
        let e = Log::from_json(text.as_bytes(), 10).expect_err("two of three missing");
        assert_eq!((e.row, e.column.as_deref()), (Some(2), Some("ay")));
    }

    #[test]
    fn csv_ignores_extra_columns_and_order() {
        let text = "extra,steering_wheel_angle,t,x,y,yaw,vx,vy,yaw_rate\nfoo,0.5,0,1,2,3,4,5,6\nbar,0.6,0.1,1,2,3,4,5,6\n";
        let log = Log::from_csv(text.as_bytes(), 10).expect("valid log");
        assert_eq!(log.len(), 2);
        assert_eq!(log.steering_wheel_angles(), &[0.5, 0.6]);
        assert_eq!(log.sample(1).t, 0.1);
        assert_eq!(log.sample(0).yaw_rate, 6.0);
    }

    /// The same two rows written by a spreadsheet of a decimal-comma locale: semicolons (or
    /// tabs) between the columns, decimal commas, quoted names, a byte-order mark and CRLF.
    #[test]
    fn csv_reads_semicolons_tabs_and_decimal_commas() {
        let comma = format!("{HEADER}0,1.5,2,0.1,5,0,0.01,-0.25\n0.04,2.1,2,0.1,5,0,0.01,0.5\n");
        let expected = Log::from_csv(comma.as_bytes(), 10).expect("the comma log");
        let semicolon = "\u{feff}\"t\";\"x\";\"y\";\"yaw\";\"vx\";\"vy\";\"yaw_rate\";\"steering_wheel_angle\"\r\n\
                         0;1,5;2;0,1;5;0;0,01;-0,25\r\n0,04;2,1;2;0,1;5;0;0,01;0,5\r\n";
        assert_eq!(
            Log::from_csv(semicolon.as_bytes(), 10),
            Ok(expected.clone())
        );
        let tab = "t\tx\ty\tyaw\tvx\tvy\tyaw_rate\tsteering_wheel_angle\n\
                   0\t1.5\t2\t0.1\t5\t0\t0.01\t-0.25\n0.04\t2,1\t2\t0.1\t5\t0\t0.01\t0.5\n";
        assert_eq!(Log::from_csv(tab.as_bytes(), 10), Ok(expected));
        // A number with a point and a comma is no number in either convention.
        let mixed = "t;x;y;yaw;vx;vy;yaw_rate;steering_wheel_angle\n0;1.234,5;2;0;5;0;0;0\n";
        let e = Log::from_csv(mixed.as_bytes(), 10).expect_err("a thousands separator");
        assert_eq!((e.row, e.column.as_deref()), (Some(1), Some("x")));
        // With commas between the columns a decimal comma is two cells, never one number.
        assert!(!CsvDialect::of_header(HEADER.as_bytes()).decimal_comma);
    }

    #[test]
    fn a_steering_wheel_beyond_three_turns_is_refused_naming_row_and_column() {
        let at = |angle: f64| format!("{HEADER}0,0,0,0,5,0,0,0\n0.04,0.2,0,0,5,0,0,{angle}\n");
        assert!(Log::from_csv(at(MAX_STEERING_WHEEL_ANGLE).as_bytes(), 10).is_ok());
        assert!(Log::from_csv(at(-MAX_STEERING_WHEEL_ANGLE).as_bytes(), 10).is_ok());
        // 90 (degrees, a quarter turn) read as radians.
        let e = Log::from_csv(at(-90.0).as_bytes(), 10).expect_err("degrees");
        assert_eq!(
            (e.row, e.column.as_deref()),
            (Some(2), Some("steering_wheel_angle"))
        );
        assert!(e.message.contains("radians"), "{}", e.message);
    }

    #[test]
    fn csv_header_of_one_column_says_how_columns_are_separated() {
        let e = Log::from_csv(
            "t|x|y|yaw|vx|vy|yaw_rate|steering_wheel_angle\n0|0|0|0|0|0|0|0\n".as_bytes(),
            10,
        )
        .expect_err("an unknown separator");
        assert_eq!(e.column.as_deref(), Some("t"));
        assert!(e.message.contains("single column"), "{}", e.message);
        let e = Log::from_csv("".as_bytes(), 10).expect_err("nothing");
        assert!(!e.message.contains("single column"), "{}", e.message);
        let e = Log::from_csv("t,x,y\n0,0,0\n".as_bytes(), 10).expect_err("missing columns");
        assert_eq!(e.column.as_deref(), Some("yaw"));
        assert!(!e.message.contains("single column"), "{}", e.message);
    }

    #[test]
    fn csv_row_limit_is_inclusive() {
        let text = format!("{HEADER}0,0,0,0,0,0,0,0\n1,0,0,0,0,0,0,0\n");
        assert!(Log::from_csv(text.as_bytes(), 2).is_ok());
        let e = Log::from_csv(text.as_bytes(), 1).expect_err("over the limit");
        assert_eq!(e.row, Some(2));
    }

    #[test]
    fn json_row_limit_is_inclusive() {
        let text = r#"{"samples":[{"t":0,"x":0,"y":0,"yaw":0,"vx":0,"vy":0,"yaw_rate":0,"steering_wheel_angle":0},
                                 {"t":1,"x":0,"y":0,"yaw":0,"vx":0,"vy":0,"yaw_rate":0,"steering_wheel_angle":0}]}"#;
        assert!(Log::from_json(text.as_bytes(), 2).is_ok());
        let e = Log::from_json(text.as_bytes(), 1).expect_err("over the limit");
        assert_eq!(e.row, Some(2));
        assert_eq!(e.pointer.as_deref(), Some("/samples/1"));
    }
}
