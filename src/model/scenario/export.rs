//! A run's trace written as another simulator or a test vehicle would log it: at any rate,
//! with the steering angle as commanded or as measured, with or without the acceleration
//! columns, with noise on the angle and jitter on the clock. The logs of the fitting's
//! recovery tests and benches (the truth is the run's driver).
//!
//! The run must have a trace finer than the rates wanted (`trace_step` a few times below the
//! log's step): states and accelerations are interpolated linearly between its rows (yaw
//! unwrapped first), and the steering is the trace's own zero-order hold: `commanded` at t
//! takes the latest trace row at or before t (the command of the latest driver step at or
//! before t), `measured` the latest row strictly before t (the angle in effect at t).

use crate::model::fitting::synthetic::Gaussian;
use crate::model::fitting::{Log, LogError, LogSample, SteeringTiming};

use super::results::Trace;

/// How to write the log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogExport {
    /// Rows per second.
    pub rate_hz: f64,
    /// Which angle the rows hold.
    pub timing: SteeringTiming,
    /// Whether to write `ax`, `ay`, `yaw_acceleration`.
    pub accelerations: bool,
    /// Standard deviation of white noise on the steering-wheel angle, degrees.
    pub noise_deg: f64,
    /// Timestamp jitter: each row's time moves uniformly within ± this fraction of the step
    /// (the row's values are the trace's at the moved time).
    pub jitter: f64,
    /// Seed of the noise and the jitter.
    pub seed: u64,
}

impl LogExport {
    /// A clean log at `rate_hz`: commanded angle, accelerations, no noise, no jitter.
    pub fn at(rate_hz: f64) -> Self {
        Self {
            rate_hz,
            timing: SteeringTiming::Commanded,
            accelerations: true,
            noise_deg: 0.0,
            jitter: 0.0,
            seed: 1,
        }
    }
}

/// Tolerance on times, s, when deciding whether a trace row is at or before a log time.
const TIME_TOLERANCE: f64 = 1e-9;

/// The trace written as a log (see the module documentation). Errors when the trace lacks a
/// column or the log would not validate.
pub fn export_log(trace: &Trace, how: &LogExport) -> Result<Log, LogError> {
    let col = |name: &str| {
        trace.column(name).ok_or_else(|| LogError {
            row: None,
            column: Some(name.to_owned()),
            pointer: None,
            message: "the trace lacks this column".to_owned(),
        })
    };
    let t = col("t")?;
    let names = ["x", "y", "yaw", "vx", "vy", "yaw_rate"];
    let mut states = Vec::with_capacity(names.len());
    for n in names {
        states.push(col(n)?);
    }
    let yaw = crate::model::fitting::log::unwrap(states[2]);
    let swa = col("steering_wheel_angle")?;
    let acc = [col("ax")?, col("ay")?, col("yaw_acceleration")?];
    let n = t.len();
    if n < 2 {
        return Err(LogError {
            row: None,
            column: None,
            pointer: None,
            message: "the trace has fewer than two rows".to_owned(),
        });
    }
    let h = 1.0 / how.rate_hz;
    let (t0, t1) = (t[0], t[n - 1]);
    let mut noise = Gaussian::new(how.seed);
    let mut jitter = Gaussian::new(how.seed.wrapping_mul(0x9E37_79B9).wrapping_add(7));
    let mut rows = Vec::new();
    let mut accels = Vec::new();
    let mut i = 0usize;
    loop {
        let nominal = t0 + i as f64 * h;
        if nominal > t1 + TIME_TOLERANCE {
            break;
        }
        let u = jitter.uniform();
        let ti = if i == 0 {
            nominal
        } else {
            (nominal + how.jitter * h * (2.0 * u - 1.0)).min(t1)
        };
        i += 1;
        let j = t.partition_point(|&x| x <= ti).clamp(1, n - 1);
        let (a, b) = (j - 1, j);
        let w = if t[b] > t[a] {
            ((ti - t[a]) / (t[b] - t[a])).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let lerp = |v: &[f64]| v[a] + w * (v[b] - v[a]);
        let held = match how.timing {
            SteeringTiming::Commanded => t.partition_point(|&x| x <= ti + TIME_TOLERANCE),
            SteeringTiming::Measured => t.partition_point(|&x| x < ti - TIME_TOLERANCE),
        };
        let angle = if held == 0 {
            // Before the first command: the initial angle (zero for a run), or the first
            // row's command for a commanded log.
            match how.timing {
                SteeringTiming::Commanded => swa[0],
                SteeringTiming::Measured => 0.0,
            }
        } else {
            swa[held - 1]
        };
        let noisy = angle + how.noise_deg.to_radians() * noise.sample();
        rows.push(LogSample {
            t: ti,
            x: lerp(states[0]),
            y: lerp(states[1]),
            yaw: lerp(&yaw),
            vx: lerp(states[3]),
            vy: lerp(states[4]),
            yaw_rate: lerp(states[5]),
            steering_wheel_angle: noisy,
        });
        accels.push([lerp(acc[0]), lerp(acc[1]), lerp(acc[2])]);
    }
    // Jitter can reorder two rows only beyond 50%; drop a row that does not advance.
    let mut keep = vec![true; rows.len()];
    let mut last = f64::NEG_INFINITY;
    for (k, r) in rows.iter().enumerate() {
        if r.t <= last {
            keep[k] = false;
        } else {
            last = r.t;
        }
    }
    let rows: Vec<(LogSample, [f64; 3])> = rows
        .into_iter()
        .zip(accels)
        .zip(keep)
        .filter_map(|(r, k)| k.then_some(r))
        .collect();
    if how.accelerations {
        Log::from_samples_with_accelerations(rows)
    } else {
        Log::from_samples(rows.into_iter().map(|(r, _)| r))
    }
}
