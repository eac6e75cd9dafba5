//! The profile search over the preview time T_p (issue 12): the least squares of K_sen and
//! TD_min (and δ̇_max) is linear-ish given T_p, but T_p enters through the preview
//! candidates' geometry, so the fit is conditional on it. The profile c(T_p) = the
//! conditional fit's residual RMS is minimised over [0, `max`]: a grid (every `grid_step`,
//! 0 included, so T_p = 0 is found exactly when the log has no preview) locates the basin,
//! Brent's search (parabolic steps through the three best points, golden-section steps
//! where a parabola would not help) refines it over the two grid cells around the best grid
//! point, and the better of the grid and the refined point is taken.
//!
//! The uncertainty is the profile-likelihood interval: with n residuals and p fitted
//! parameters, SSR(T_p) − SSR_min = SSR_min/(n − p) is the 1σ level of a Gaussian least
//! squares (Δχ² = 1 with σ² = SSR_min/(n − p)); in RMS terms c² = c_min²·(1 + 1/(n − p)).
//! The interval is found on each side by false position on c − level, bracketed by grid
//! points; its half-width is reported.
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
    /// Tolerance of the refined T_p, s: the minimum lies within it of the point found.
    /// Default 0.002.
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

/// The grid's preview times, in the order [`minimize_profile`] asks for them: i·`grid_step`
/// (the step at least 1 ms) for i from 0 to `max`/`grid_step` rounded, clamped to `max`. A
/// caller may compute their costs beforehand (they are independent) and answer from a memo.
pub fn grid_times(search: &PreviewSearch) -> Vec<f64> {
    let step = search.grid_step.max(1e-3);
    let n = (search.max / step).round().max(1.0) as usize;
    (0..=n).map(|i| (i as f64 * step).min(search.max)).collect()
}

/// Minimise `cost` over [0, search.max] (module doc). `None` when the cost is undefined at
/// every grid point.
pub fn minimize_profile(
    cost: &dyn Fn(f64) -> Option<f64>,
    search: &PreviewSearch,
) -> Option<ProfileMinimum> {
    let grid: Vec<ProfilePoint> = grid_times(search)
        .into_iter()
        .map(|t| ProfilePoint {
            preview_time: t,
            cost: cost(t).filter(|c| c.is_finite()),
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
    // Refine over the two cells around the best grid point (the minimum may lie on either
    // side of it): one search bracketed by the neighbours, started from the parabola through
    // the three grid points.
    let t0 = grid[best_i].preview_time;
    let cost_of = |i: usize| grid[i].cost.unwrap_or(f64::INFINITY);
    let lo = (best_i > 0).then(|| (grid[best_i - 1].preview_time, cost_of(best_i - 1)));
    let hi =
        (best_i + 1 < grid.len()).then(|| (grid[best_i + 1].preview_time, cost_of(best_i + 1)));
    let a = lo.map_or(t0, |(t, _)| t);
    let b = hi.map_or(t0, |(t, _)| t);
    if b > a
        && let Some((t, c)) = brent(cost, a, b, (t0, best), [lo, hi], search.tolerance)
        && c < out.cost
    {
        out.preview_time = t;
        out.cost = c;
    }
    Some(out)
}

/// 1 − the golden ratio's conjugate, (3 − √5)/2: the golden-section step of [`brent`].
const GOLDEN_STEP: f64 = 1.0 - INV_PHI;

/// Brent's minimisation of `cost` on [a, b] from the point `x` (its cost `fx`, the least
/// known in the bracket) and the bracket's known ends `known` (their costs seed the first
/// parabola): a parabolic step through the three best points where it falls well inside the
/// bracket and shrinks the step, a golden-section step otherwise, until the minimum is
/// within `tol` of the best point (the golden section's own criterion, met in far fewer
/// evaluations on a smooth profile). Returns the best point met and its cost.
fn brent(
    cost: &dyn Fn(f64) -> Option<f64>,
    mut a: f64,
    mut b: f64,
    (mut x, mut fx): (f64, f64),
    known: [Option<(f64, f64)>; 2],
    tol: f64,
) -> Option<(f64, f64)> {
    let f = |t: f64| cost(t).filter(|c| c.is_finite()).unwrap_or(f64::INFINITY);
    // w the second best point, v the one before it: the known ends, the better as w.
    let mut ends: Vec<(f64, f64)> = known.into_iter().flatten().collect();
    ends.sort_by(|p, q| p.1.total_cmp(&q.1));
    let (mut w, mut fw) = ends.first().copied().unwrap_or((x, fx));
    let (mut v, mut fv) = ends.get(1).copied().unwrap_or((w, fw));
    // The step before last (large: the first step may be parabolic) and the last step.
    let mut e = b - a;
    let mut d = 0.0f64;
    let tol1 = 0.5 * tol.max(1e-9);
    let tol2 = 2.0 * tol1;
    for _ in 0..100 {
        let m = 0.5 * (a + b);
        if (x - m).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let mut parabolic = false;
        if e.abs() > tol1 {
            // The vertex of the parabola through (v, fv), (w, fw), (x, fx): x + p/q.
            let r = (x - w) * (fx - fv);
            let mut q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            } else {
                q = -q;
            }
            let before = e;
            // Taken only when finite, inside the bracket and shorter than half the step
            // before last (else the search could crawl).
            if p.is_finite()
                && q.is_finite()
                && p.abs() < (0.5 * q * before).abs()
                && p > q * (a - x)
                && p < q * (b - x)
            {
                e = d;
                d = p / q;
                let u = x + d;
                if u - a < tol2 || b - u < tol2 {
                    d = tol1.copysign(m - x);
                }
                parabolic = true;
            }
        }
        if !parabolic {
            e = if x >= m { a - x } else { b - x };
            d = GOLDEN_STEP * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = f(u);
        if fu <= fx {
            if u >= x {
                a = x;
            } else {
                b = x;
            }
            (v, fv) = (w, fw);
            (w, fw) = (x, fx);
            (x, fx) = (u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv) = (w, fw);
                (w, fw) = (u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    fx.is_finite().then_some((x, fx))
}

/// The half-width of the profile interval {T_p : cost(T_p) ≤ `level`} around the minimum at
/// `t_min` within [0, `max`] (on each side: out along the grid of `step`, whose costs the
/// caller has met already, to the first point above the level, then false position on
/// cost − level to `tol`; an interval reaching an end stops there). The mean of the two
/// sides' distances.
pub fn profile_half_width(
    cost: &dyn Fn(f64) -> Option<f64>,
    t_min: f64,
    level: f64,
    max: f64,
    step: f64,
    tol: f64,
) -> f64 {
    // cost − level, +∞ where the cost is undefined (above the level).
    let excess = |t: f64| {
        cost(t)
            .filter(|c| c.is_finite())
            .map_or(f64::INFINITY, |c| c - level)
    };
    let step = step.max(1e-9);
    let tol = tol.max(1e-9);
    let side = |dir: f64| {
        // Walk out a grid point at a time until above the level or at an end.
        let mut inside = (t_min, excess(t_min).min(0.0));
        let mut out = t_min;
        let above = loop {
            // The next grid point beyond `out` in `dir`.
            let mut k = (out / step).floor() + if dir > 0.0 { 1.0 } else { 0.0 };
            while (k * step - out) * dir <= 0.0 {
                k += dir;
            }
            let t = (k * step).clamp(0.0, max);
            if (t - out) * dir <= 0.0 {
                return (inside.0 - t_min).abs();
            }
            let g = excess(t);
            if g > 0.0 {
                break (t, g);
            }
            inside = (t, g);
            out = t;
        };
        // False position (Illinois: the end that stays twice running has its excess
        // halved), each point kept a quarter of `tol` inside the bracket so it closes.
        let ((mut a, mut ga), (mut b, mut gb)) = (inside, above);
        let mut last = 0i8;
        while (b - a).abs() > tol {
            let mut m = if gb.is_finite() && gb > ga {
                a + (b - a) * (-ga / (gb - ga))
            } else {
                0.5 * (a + b)
            };
            let (lo, hi) = (a.min(b) + 0.25 * tol, a.max(b) - 0.25 * tol);
            m = m.clamp(lo, hi);
            let gm = excess(m);
            if gm > 0.0 {
                (b, gb) = (m, gm);
                if last == 1 {
                    ga *= 0.5;
                }
                last = 1;
            } else {
                (a, ga) = (m, gm);
                if last == -1 {
                    gb *= 0.5;
                }
                last = -1;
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
    fn the_search_asks_for_the_grid_times_first_bit_for_bit() {
        // A caller computes the grid's costs beforehand from `grid_times` and answers the
        // search from a memo keyed by the bits: the search's first questions must be them.
        for search in [
            PreviewSearch::default(),
            PreviewSearch {
                max: 1.9,
                grid_step: 0.3,
                ..PreviewSearch::default()
            },
            PreviewSearch {
                max: 2.0,
                grid_step: 0.3,
                ..PreviewSearch::default()
            },
        ] {
            let asked = std::cell::RefCell::new(Vec::new());
            let cost = |t: f64| {
                asked.borrow_mut().push(t);
                Some((t - 0.8).abs())
            };
            minimize_profile(&cost, &search).expect("a minimum");
            let grid = grid_times(&search);
            let asked = asked.into_inner();
            assert!(asked.len() > grid.len(), "the refinement asks more");
            let first: Vec<u64> = asked[..grid.len()].iter().map(|t| t.to_bits()).collect();
            let expected: Vec<u64> = grid.iter().map(|t| t.to_bits()).collect();
            assert_eq!(first, expected);
            assert_eq!(grid.first(), Some(&0.0));
            // 1.9 / 0.3 rounds to 6 steps (the last 1.8); 2.0 / 0.3 to 7, clamped to 2.0.
            assert!(grid.iter().all(|t| *t <= search.max));
            assert!(search.max - grid[grid.len() - 1] < search.grid_step);
        }
    }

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
    fn a_smooth_profile_is_refined_in_few_evaluations() {
        // A smooth, asymmetric profile: the parabolic steps reach the tolerance in far
        // fewer evaluations than golden section (about 12 a cell, 24 for both cells).
        let calls = std::cell::Cell::new(0usize);
        let cost = |t: f64| {
            calls.set(calls.get() + 1);
            Some((t - 1.31).powi(2) + 0.05 * (t - 1.31).powi(3) + 0.2)
        };
        let search = PreviewSearch::default();
        let m = minimize_profile(&cost, &search).expect("a minimum");
        assert!((m.preview_time - 1.31).abs() < search.tolerance, "{m:?}");
        let grid = m.grid.len();
        assert_eq!(grid, 11);
        let refinement = calls.get() - grid;
        assert!(refinement <= 8, "{refinement} evaluations after the grid");
        // The interval: cost ≤ 0.2 + 0.01 within about ±0.1 of the minimum.
        calls.set(0);
        let h = profile_half_width(&cost, m.preview_time, 0.21, 2.5, 0.25, 1e-3);
        assert!((h - 0.1).abs() < 2e-3, "{h}");
        assert!(
            calls.get() <= 16,
            "{} evaluations for the interval",
            calls.get()
        );
    }

    #[test]
    fn a_sharp_minimum_between_grid_points_beats_the_grid() {
        // |t − 0.6| has its minimum between the grid points 0.5 and 0.75.
        let cost = |t: f64| Some((t - 0.6).abs());
        let m = minimize_profile(&cost, &PreviewSearch::default()).expect("a minimum");
        assert!((m.preview_time - 0.6).abs() < 0.003, "{m:?}");
    }
}
