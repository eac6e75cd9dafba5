//! Goodness of fit as in the paper's Table 3: errors of the model's steering-wheel angle
//! against the log's.

use serde::{Deserialize, Serialize};

/// Table 3's figures for one comparison of steering-wheel angle series.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitStatistics {
    /// Mean of |model − log|, degrees of steering wheel.
    pub mean_abs_error_deg: f64,
    /// Standard deviation of (model − log), degrees of steering wheel (population: 1/n).
    pub std_error_deg: f64,
    /// Mean absolute error over the largest |logged angle|; `None` if the log never steers.
    pub normalized_mean_abs_error: Option<f64>,
    /// Standard deviation of the error over the largest |logged angle|; `None` likewise.
    pub normalized_std_error: Option<f64>,
    /// Pearson correlation of model and log; `None` if either series is constant.
    pub correlation: Option<f64>,
    /// Samples compared.
    pub samples: usize,
}

/// Why two series cannot be compared.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StatisticsError {
    /// The series differ in length.
    #[error("model has {model} samples, log has {log}")]
    LengthMismatch {
        /// Model length.
        model: usize,
        /// Log length.
        log: usize,
    },
    /// Nothing to compare.
    #[error("no samples to compare")]
    Empty,
    /// A value is NaN or infinite.
    #[error("sample {0} is not finite")]
    NotFinite(usize),
}

/// Compare a model's steering-wheel angle series with a log's, both in radians, sample by
/// sample (Table 3: mean absolute error, error standard deviation, both also over the
/// largest logged |angle|, and the correlation coefficient).
pub fn statistics(model: &[f64], log: &[f64]) -> Result<FitStatistics, StatisticsError> {
    if model.len() != log.len() {
        return Err(StatisticsError::LengthMismatch {
            model: model.len(),
            log: log.len(),
        });
    }
    let n = model.len();
    if n == 0 {
        return Err(StatisticsError::Empty);
    }
    if let Some(i) = model
        .iter()
        .zip(log)
        .position(|(m, l)| !m.is_finite() || !l.is_finite())
    {
        return Err(StatisticsError::NotFinite(i));
    }
    let nf = n as f64;
    let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / nf;
    let mean_abs = mean(&mut model.iter().zip(log).map(|(m, l)| (m - l).abs()));
    let mean_err = mean(&mut model.iter().zip(log).map(|(m, l)| m - l));
    let var_err = mean(
        &mut model
            .iter()
            .zip(log)
            .map(|(m, l)| (m - l - mean_err).powi(2)),
    );
    let std_err = var_err.sqrt();
    let max_log = log.iter().fold(0.0f64, |a, l| a.max(l.abs()));
    let mean_m = mean(&mut model.iter().copied());
    let mean_l = mean(&mut log.iter().copied());
    let (mut sml, mut smm, mut sll) = (0.0, 0.0, 0.0);
    for (m, l) in model.iter().zip(log) {
        let (dm, dl) = (m - mean_m, l - mean_l);
        sml += dm * dl;
        smm += dm * dm;
        sll += dl * dl;
    }
    let correlation = (smm > 0.0 && sll > 0.0).then(|| (sml / (smm * sll).sqrt()).clamp(-1.0, 1.0));
    let normalized = |x: f64| (max_log > 0.0).then(|| x / max_log);
    Ok(FitStatistics {
        mean_abs_error_deg: mean_abs.to_degrees(),
        std_error_deg: std_err.to_degrees(),
        normalized_mean_abs_error: normalized(mean_abs),
        normalized_std_error: normalized(std_err),
        correlation,
        samples: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed() {
        // Errors (model − log): 1, −1, 1, 3 degrees; |e| mean 1.5; mean e 1; variance
        // (0 + 4 + 0 + 4)/4 = 2; std √2; max |log| 10°.
        let d = std::f64::consts::PI / 180.0;
        let log = [0.0, 10.0 * d, -5.0 * d, 2.0 * d];
        let model = [1.0 * d, 9.0 * d, -4.0 * d, 5.0 * d];
        let s = statistics(&model, &log).expect("stats");
        assert!((s.mean_abs_error_deg - 1.5).abs() < 1e-12);
        assert!((s.std_error_deg - 2f64.sqrt()).abs() < 1e-12);
        assert!((s.normalized_mean_abs_error.expect("steers") - 0.15).abs() < 1e-12);
        assert!((s.normalized_std_error.expect("steers") - 2f64.sqrt() / 10.0).abs() < 1e-12);
        // Correlation by hand: log (0,10,−5,2) mean 1.75; model (1,9,−4,5) mean 2.75.
        let dl = [-1.75, 8.25, -6.75, 0.25];
        let dm = [-1.75, 6.25, -6.75, 2.25];
        let sml: f64 = dl.iter().zip(&dm).map(|(a, b)| a * b).sum();
        let sll: f64 = dl.iter().map(|a| a * a).sum();
        let smm: f64 = dm.iter().map(|a| a * a).sum();
        let r = sml / (sll * smm).sqrt();
        assert!((s.correlation.expect("varies") - r).abs() < 1e-12);
        assert_eq!(s.samples, 4);
    }

    #[test]
    fn identical_series_are_perfect_and_shift_keeps_correlation() {
        let log: Vec<f64> = (0..50).map(|i| (i as f64 * 0.1).sin()).collect();
        let s = statistics(&log, &log).expect("stats");
        assert_eq!(s.mean_abs_error_deg, 0.0);
        assert!((s.correlation.expect("varies") - 1.0).abs() < 1e-12);
        let shifted: Vec<f64> = log.iter().map(|v| v + 0.01).collect();
        let s = statistics(&shifted, &log).expect("stats");
        assert!((s.mean_abs_error_deg - 0.01f64.to_degrees()).abs() < 1e-9);
        assert!(s.std_error_deg < 1e-9);
        assert!((s.correlation.expect("varies") - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs() {
        assert!(matches!(
            statistics(&[0.0], &[0.0, 1.0]),
            Err(StatisticsError::LengthMismatch { model: 1, log: 2 })
        ));
        assert_eq!(statistics(&[], &[]), Err(StatisticsError::Empty));
        assert_eq!(
            statistics(&[f64::NAN], &[0.0]),
            Err(StatisticsError::NotFinite(0))
        );
        let s = statistics(&[0.1, 0.1], &[0.0, 0.0]).expect("stats");
        assert_eq!(s.normalized_mean_abs_error, None);
        assert_eq!(s.correlation, None);
    }
}
