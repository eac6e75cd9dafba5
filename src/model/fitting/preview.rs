//! The profile search over the preview time T_p (issue 12): the least squares of K_sen and
//! TD_min (and δ̇_max) is linear-ish given T_p, but T_p enters through the preview
//! candidates' geometry, so the fit is conditional on it. The profile c(T_p) = the
//! conditional fit's residual RMS is minimised over [0, `max`]: a grid (every `grid_step`,
//! 0 included, so T_p = 0 is found exactly when the log has no preview) locates the basin,
//! golden-section search refines it within the grid cell on each side of the best grid
//! point, and the better of the grid and the refined point is taken.
//!
//! The uncertainty is the profile-likelihood interval: with n residuals and p fitted
//! parameters, SSR(T_p) − SSR_min = SSR_min/(n − p) is the 1σ level of a Gaussian least
//! squares (Δχ² = 1 with σ² = SSR_min/(n − p)); in RMS terms c² = c_min²·(1 + 1/(n − p)).
//! The interval is found by bisection on each side; its half-width is reported.
//!
//! A long log's profile runs on an evenly strided subset of its steps (every m-th, at most
//! `max_profile_steps`): each step's sample is its own (its state and its two angles), so
//! the subset is a smaller sample of the same regression, its profile has the same minimum
//! in expectation, and its interval is wider by √(n/n_sub) for n_sub of n samples used
//! (the half-width of a least-squares profile interval goes as 1/√n); the fit scales it by
//! √(n_sub/n) back to the whole log. The T_p of a 10,000 s log at 24 Hz (240,000 steps)
//! then comes from 20,000 of them, and the final fit at that T_p from all of them.
//!
//! Pure: the cost is a closure, nothing here knows logs or snapshots.

use serde::{Deserialize, Serialize};

/// The search's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PreviewSearch {
    /// Whether T_p is fitted at all (when not, the fit assumes T_p = 0). Default true.
    pub enabled: bool,
    /// Largest T_p searched, s. Default 2.5.
    pub max: f64,
    /// Grid step, s. Default 0.25.
    pub grid_step: f64,
    /// Golden-section tolerance on T_p, s. Default 0.002.
    pub tolerance: f64,
    /// Most regression steps the profile evaluates at each T_p. A longer log's profile
    /// takes every m-th step (m the smallest stride within the bound, an evenly spread
    /// subset), and the final fit of K_sen, TD_min and δ̇_max at the chosen T_p uses every
    /// step; the uncertainty is scaled to the whole log (module doc). Default 20,000
    /// (about 14 minutes at T_s = 1/24 s).
    pub max_profile_steps: usize,
}

impl Default for PreviewSearch {
    fn default() -> Self {
        Self {
            enabled: true,
            max: 2.5,
            grid_step: 0.25,
            tolerance: 0.002,
            max_profile_steps: 20_000,
        }
    }
}

/// One point of the profile.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    /// T_p, s.
    pub preview_time: f64,
    /// The conditional fit's cost (residual RMS) there; `None` where the fit failed.
    pub cost: Option<f64>,
}

/// The minimum of the profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileMinimum {
    /// The minimising T_p, s.
    pub preview_time: f64,
    /// Its cost.
    pub cost: f64,
    /// The grid's points.
    pub grid: Vec<ProfilePoint>,
    /// Whether every grid cost is the same to 1e-9 relative: the cost does not depend on
    /// T_p, and the data cannot tell it.
    pub flat: bool,
}

/// The golden ratio's conjugate (√5 − 1)/2.
const INV_PHI: f64 = 0.618_033_988_749_894_9;

/// Minimise `cost` over [0, search.max] (module doc). `None` when the cost is undefined at
/// every grid point.
pub fn minimize_profile(
    cost: &dyn Fn(f64) -> Option<f64>,
    search: &PreviewSearch,
) -> Option<ProfileMinimum> {
    let step = search.grid_step.max(1e-3);
    let n = (search.max / step).round().max(1.0) as usize;
    let grid: Vec<ProfilePoint> = (0..=n)
        .map(|i| {
            let t = (i as f64 * step).min(search.max);
            ProfilePoint {
                preview_time: t,
                cost: cost(t).filter(|c| c.is_finite()),
            }
        })
        .collect();
    let (best_i, best) = grid
        .iter()
        .enumerate()
        .filter_map(|(i, p)| p.cost.map(|c| (i, c)))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let costs: Vec<f64> = grid.iter().filter_map(|p| p.cost).collect();
    let hi = costs.iter().copied().fold(f64::MIN, f64::max);
    let flat = costs.len() == grid.len() && hi - best <= 1e-9 * best.abs().max(1e-300);
    let mut out = ProfileMinimum {
        preview_time: grid[best_i].preview_time,
        cost: best,
        grid: grid.clone(),
        flat,
    };
    if flat {
        return Some(out);
    }
    // Refine in each neighbouring cell (the minimum may lie on either side of the best grid
    // point).
    let t0 = grid[best_i].preview_time;
    let cells = [
        (best_i > 0).then(|| (grid[best_i - 1].preview_time, t0)),
        (best_i + 1 < grid.len()).then(|| (t0, grid[best_i + 1].preview_time)),
    ];
    for (a, b) in cells.into_iter().flatten() {
        if let Some((t, c)) = golden_section(cost, a, b, search.tolerance)
            && c < out.cost
        {
            out.preview_time = t;
            out.cost = c;
        }
    }
    Some(out)
}

/// Golden-section search for a minimum of `cost` on [a, b] to `tol`; the best point met.
fn golden_section(
    cost: &dyn Fn(f64) -> Option<f64>,
    mut a: f64,
    mut b: f64,
    tol: f64,
) -> Option<(f64, f64)> {
    let f = |t: f64| cost(t).filter(|c| c.is_finite()).unwrap_or(f64::INFINITY);
    let mut c = b - INV_PHI * (b - a);
    let mut d = a + INV_PHI * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    let mut best = if fc <= fd { (c, fc) } else { (d, fd) };
    let mut iterations = 0;
    while (b - a).abs() > tol.max(1e-9) && iterations < 100 {
        iterations += 1;
        if fc <= fd {
            b = d;
            d = c;
            fd = fc;
            c = b - INV_PHI * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + INV_PHI * (b - a);
            fd = f(d);
        }
        for (t, v) in [(c, fc), (d, fd)] {
            if v < best.1 {
                best = (t, v);
            }
        }
    }
    best.1.is_finite().then_some(best)
}

/// The half-width of the profile interval {T_p : cost(T_p) ≤ `level`} around the minimum at
/// `t_min` within [0, `max`] (bisection to `tol` on each side; an interval reaching an end
/// stops there). The mean of the two sides' distances.
pub fn profile_half_width(
    cost: &dyn Fn(f64) -> Option<f64>,
    t_min: f64,
    level: f64,
    max: f64,
    step: f64,
    tol: f64,
) -> f64 {
    let above = |t: f64| cost(t).is_none_or(|c| !c.is_finite() || c > level);
    let side = |dir: f64| {
        // Walk out a grid step at a time until above the level or at an end.
        let mut inside = t_min;
        let mut out = t_min;
        loop {
            let t = (out + dir * step).clamp(0.0, max);
            if t == out {
                return (inside - t_min).abs();
            }
            if above(t) {
                out = t;
                break;
            }
            inside = t;
            out = t;
        }
        let (mut a, mut b) = (inside, out);
        while (b - a).abs() > tol.max(1e-9) {
            let m = 0.5 * (a + b);
            if above(m) {
                b = m;
            } else {
                a = m;
            }
        }
        (0.5 * (a + b) - t_min).abs()
    };
    0.5 * (side(-1.0) + side(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_an_interior_minimum_off_the_grid() {
        let cost = |t: f64| Some((t - 1.037).powi(2) + 0.1);
        let m = minimize_profile(&cost, &PreviewSearch::default()).expect("a minimum");
        assert!((m.preview_time - 1.037).abs() < 0.002, "{m:?}");
        assert!(!m.flat);
        // cost ≤ 0.1 + 0.01 within ±0.1 of the minimum.
        let h = profile_half_width(&cost, m.preview_time, 0.11, 2.5, 0.25, 1e-4);
        assert!((h - 0.1).abs() < 2e-3, "{h}");
    }

    #[test]
    fn zero_is_found_exactly_and_a_flat_profile_is_reported() {
        let cost = |t: f64| Some(t.abs().sqrt());
        let m = minimize_profile(&cost, &PreviewSearch::default()).expect("a minimum");
        assert_eq!(m.preview_time, 0.0);
        assert_eq!(m.cost, 0.0);
        let flat = minimize_profile(&|_| Some(0.3), &PreviewSearch::default()).expect("flat");
        assert!(flat.flat);
        assert!(minimize_profile(&|_| None, &PreviewSearch::default()).is_none());
    }

    #[test]
    fn a_sharp_minimum_between_grid_points_beats_the_grid() {
        // |t − 0.6| has its minimum between the grid points 0.5 and 0.75.
        let cost = |t: f64| Some((t - 0.6).abs());
        let m = minimize_profile(&cost, &PreviewSearch::default()).expect("a minimum");
        assert!((m.preview_time - 0.6).abs() < 0.003, "{m:?}");
    }
}
