//! Table 1 of the paper: the highest collision-free speed of the tight gap (§3.1) per gap
//! and d_x, found by an upward scan (collision-free is not monotone in speed, NOTES.md).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::builtins::{Builtin, TightGap};
use super::simulate::simulate;
use super::spec::{ResolvedScenario, ScenarioError, ScenarioSpec, Scene, Settings};

/// The paper's gaps, m (rows of Table 1).
pub const TABLE1_GAPS: [f64; 4] = [0.2, 0.4, 0.6, 0.9];
/// The paper's d_x, m (columns of Table 1; §3.1's list is a misprint, NOTES.md error 5).
pub const TABLE1_DX: [f64; 5] = [20.0, 30.0, 40.0, 50.0, 60.0];
/// Table 1 of the paper, km/h, by gap then d_x.
pub const TABLE1_PAPER_KMH: [[f64; 5]; 4] = [
    [45.0, 75.0, 95.0, 110.0, 125.0],
    [50.0, 80.0, 100.0, 125.0, 145.0],
    [60.0, 85.0, 105.0, 130.0, 155.0],
    [70.0, 90.0, 115.0, 140.0, 170.0],
];

/// The outcome of an upward speed scan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpeedScan {
    /// The last speed before the first collision, km/h; `None` when the lowest speed
    /// collides.
    pub max_speed_kmh: Option<f64>,
    /// The first colliding speed, km/h; `None` when no speed collides.
    pub first_collision_kmh: Option<f64>,
    /// Collision-free windows above the first collision, `[from, to]` km/h inclusive.
    pub windows_kmh: Vec<[f64; 2]>,
}

/// The speeds of the grid min, min + step, ... ≤ max.
pub fn speed_grid(min: f64, max: f64, step: f64) -> Vec<f64> {
    let n = speed_count(min, max, step) as usize;
    (0..n).map(|i| min + i as f64 * step).collect()
}

/// How many speeds [`speed_grid`] returns, counted without building the grid: a caller
/// bounds this first, since a vanishing step would otherwise allocate without limit. A
/// float, as the count of a tiny step does not fit an integer.
pub fn speed_count(min: f64, max: f64, step: f64) -> f64 {
    if !(step > 0.0 && max >= min) {
        return 1.0;
    }
    ((max - min) / step + 1e-9).floor() + 1.0
}

/// Summarise a scan from (speed, collided) pairs in increasing speed.
pub fn summarise_scan(outcomes: &[(f64, bool)]) -> SpeedScan {
    let first = outcomes.iter().position(|(_, c)| *c);
    let Some(first) = first else {
        return SpeedScan {
            max_speed_kmh: outcomes.last().map(|(v, _)| *v),
            first_collision_kmh: None,
            windows_kmh: Vec::new(),
        };
    };
    let mut windows = Vec::new();
    let mut open: Option<f64> = None;
    let mut last_free = 0.0;
    for &(v, c) in &outcomes[first..] {
        match (c, open) {
            (false, None) => {
                open = Some(v);
                last_free = v;
            }
            (false, Some(_)) => last_free = v,
            (true, Some(a)) => {
                windows.push([a, last_free]);
                open = None;
            }
            (true, None) => {}
        }
    }
    if let Some(a) = open {
        windows.push([a, last_free]);
    }
    SpeedScan {
        max_speed_kmh: first.checked_sub(1).map(|i| outcomes[i].0),
        first_collision_kmh: Some(outcomes[first].0),
        windows_kmh: windows,
    }
}

/// Scan speeds upward from `min` to `max` km/h in `step` (every speed is run: no bisection),
/// in parallel. `spec_at(v)` gives the scenario at speed v km/h.
pub fn max_speed_scan(
    spec_at: impl Fn(f64) -> Result<ResolvedScenario, ScenarioError> + Sync,
    min: f64,
    max: f64,
    step: f64,
) -> Result<SpeedScan, ScenarioError> {
    let speeds = speed_grid(min, max, step);
    let outcomes: Result<Vec<(f64, bool)>, ScenarioError> = speeds
        .par_iter()
        .map(|&v| {
            let spec = spec_at(v)?;
            Ok((v, simulate(&spec)?.summary.collided))
        })
        .collect();
    Ok(summarise_scan(&outcomes?))
}

/// One cell of Table 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table1Cell {
    /// Gap, m.
    pub gap: f64,
    /// d_x, m.
    pub dx: f64,
    /// The last speed before the first collision, km/h.
    pub max_speed_kmh: Option<f64>,
    /// The paper's value, km/h.
    pub paper_kmh: f64,
    /// Collision-free windows above the first collision, km/h.
    pub windows_kmh: Vec<[f64; 2]>,
}

/// Table 1 as computed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table1 {
    /// One entry per (gap, d_x), gap-major.
    pub cells: Vec<Table1Cell>,
}

/// The tight gap at (gap, d_x, speed) with `base` for every other parameter and `settings`.
pub fn tight_gap_at(
    base: &TightGap,
    settings: &Settings,
    gap: f64,
    dx: f64,
    speed_kmh: f64,
) -> Result<ResolvedScenario, ScenarioError> {
    ScenarioSpec {
        scene: Scene::Builtin(Builtin::TightGap(TightGap {
            gap,
            dx,
            speed_kmh,
            ..*base
        })),
        settings: settings.clone(),
    }
    .resolve()
}

/// Compute Table 1 over the paper's grid, scanning `min..=max` km/h in `step`; `progress`
/// is called once per finished run (from worker threads).
pub fn table1(
    base: &TightGap,
    settings: &Settings,
    min: f64,
    max: f64,
    step: f64,
    progress: Option<&(dyn Fn() + Sync)>,
) -> Result<Table1, ScenarioError> {
    let speeds = speed_grid(min, max, step);
    let mut jobs = Vec::new();
    for (gi, gap) in TABLE1_GAPS.iter().enumerate() {
        for (di, dx) in TABLE1_DX.iter().enumerate() {
            for v in &speeds {
                jobs.push((gi, di, *gap, *dx, *v));
            }
        }
    }
    let results: Result<Vec<(usize, usize, f64, bool)>, ScenarioError> = jobs
        .par_iter()
        .map(|&(gi, di, gap, dx, v)| {
            let spec = tight_gap_at(base, settings, gap, dx, v)?;
            let collided = simulate(&spec)?.summary.collided;
            if let Some(p) = progress {
                p();
            }
            Ok((gi, di, v, collided))
        })
        .collect();
    let results = results?;
    let mut cells = Vec::new();
    for (gi, gap) in TABLE1_GAPS.iter().enumerate() {
        for (di, dx) in TABLE1_DX.iter().enumerate() {
            let outcomes: Vec<(f64, bool)> = results
                .iter()
                .filter(|r| r.0 == gi && r.1 == di)
                .map(|r| (r.2, r.3))
                .collect();
            let scan = summarise_scan(&outcomes);
            cells.push(Table1Cell {
                gap: *gap,
                dx: *dx,
                max_speed_kmh: scan.max_speed_kmh,
                paper_kmh: TABLE1_PAPER_KMH[gi][di],
                windows_kmh: scan.windows_kmh,
            });
        }
    }
    Ok(Table1 { cells })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_summary_reports_last_free_speed_and_windows() {
        let o: Vec<(f64, bool)> = [false, false, true, true, false, false, true, false]
            .iter()
            .enumerate()
            .map(|(i, c)| (20.0 + i as f64, *c))
            .collect();
        let s = summarise_scan(&o);
        assert_eq!(s.max_speed_kmh, Some(21.0));
        assert_eq!(s.first_collision_kmh, Some(22.0));
        assert_eq!(s.windows_kmh, vec![[24.0, 25.0], [27.0, 27.0]]);
        let none = summarise_scan(&[(20.0, true), (21.0, false)]);
        assert_eq!(none.max_speed_kmh, None);
        assert_eq!(none.windows_kmh, vec![[21.0, 21.0]]);
    }

    #[test]
    fn speed_grid_includes_both_ends() {
        let g = speed_grid(20.0, 250.0, 1.0);
        assert_eq!(g.len(), 231);
        assert_eq!(g[230], 250.0);
        assert_eq!(speed_count(20.0, 250.0, 1.0), 231.0);
        // A vanishing step is counted, not built.
        assert!(speed_count(1.0, 400.0, 1e-300) > 1e300);
        assert_eq!(speed_grid(5.0, 4.0, 1.0), [5.0]);
    }
}
