//! Fidelity to the paper's Table 1 on the 14-DOF plant: the issue's targets, checked on the
//! real closed loop (docs/fidelity.md has the full table and the reasons for its misses).

use rayon::prelude::*;
use tdsteer::model::scenario::builtins::TightGap;
use tdsteer::model::scenario::simulate;
use tdsteer::model::scenario::spec::Settings;
use tdsteer::model::scenario::table1::{TABLE1_DX, TABLE1_GAPS, TABLE1_PAPER_KMH, tight_gap_at};

/// The last speed before the first collision, scanning up from 20 km/h in 1 km/h steps (the
/// Table 1 definition, stopping at the first collision: the windows above it are not
/// needed here). `None` if nothing collides up to twice the paper's value.
fn max_speed(gap: f64, dx: f64, paper: f64) -> Option<f64> {
    let base = TightGap::default();
    let settings = Settings::default();
    let mut last = None;
    let mut v = 20.0;
    while v <= 2.0 * paper {
        let spec = tight_gap_at(&base, &settings, gap, dx, v).expect("a valid tight gap");
        if simulate(&spec).expect("the 14-DOF runs").summary.collided {
            return last;
        }
        last = Some(v);
        v += 1.0;
    }
    None
}

#[test]
fn table1_on_the_14_dof_meets_the_issue_targets() {
    let cells: Vec<(usize, usize)> = (0..TABLE1_GAPS.len())
        .flat_map(|g| (0..TABLE1_DX.len()).map(move |d| (g, d)))
        .collect();
    let ours: Vec<f64> = cells
        .par_iter()
        .map(|&(g, d)| {
            let paper = TABLE1_PAPER_KMH[g][d];
            max_speed(TABLE1_GAPS[g], TABLE1_DX[d], paper).unwrap_or_else(|| {
                panic!("gap {} dx {}: no collision", TABLE1_GAPS[g], TABLE1_DX[d])
            })
        })
        .collect();
    let at = |g: usize, d: usize| ours[g * TABLE1_DX.len() + d];
    let mut ratios: Vec<f64> = cells
        .iter()
        .map(|&(g, d)| at(g, d) / TABLE1_PAPER_KMH[g][d])
        .collect();
    let within = |tol: f64| {
        ratios
            .iter()
            .filter(|r| (*r - 1.0).abs() <= tol + 1e-12)
            .count()
    };
    assert!(
        within(0.2) >= 15,
        "within 20%: {} of 20, {ratios:?}",
        within(0.2)
    );
    assert_eq!(within(0.5), 20, "{ratios:?}");
    ratios.sort_by(f64::total_cmp);
    let median = 0.5 * (ratios[9] + ratios[10]);
    assert!((0.85..=1.15).contains(&median), "median ratio {median}");
    // Non-decreasing along gap and along d_x, with 5 km/h of slack (the paper's grid).
    for g in 0..TABLE1_GAPS.len() {
        for d in 0..TABLE1_DX.len() {
            if d + 1 < TABLE1_DX.len() {
                assert!(
                    at(g, d + 1) >= at(g, d) - 5.0,
                    "along d_x at gap {g}, dx {d}"
                );
            }
            if g + 1 < TABLE1_GAPS.len() {
                assert!(
                    at(g + 1, d) >= at(g, d) - 5.0,
                    "along gap at gap {g}, dx {d}"
                );
            }
        }
    }
}
