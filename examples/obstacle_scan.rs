//! The scans behind docs/fidelity.md §3.2 and §4.3 (issue 12), in parallel over speeds.
//!
//! `cargo run --release --example obstacle_scan -- table2 fourteen_dof 40 80`: one line per
//! speed (collided, object, time, clearances); `... -- turn 30 60 [T_p]`: the four presets on the
//! 90° turn (on the road, final yaw, steering-wheel peak); `... -- table1 fourteen_dof [T_p]`:
//! Table 1's 20 cells for the ideal driver (last speed before the first collision, 20 → 250 km/h, 1 km/h).

use rayon::prelude::*;
use serde_json::{Value, json};
use tdsteer::model::scenario::builtins::TightGap;
use tdsteer::model::scenario::spec::{PlantKind, Settings};
use tdsteer::model::scenario::table1::{TABLE1_DX, TABLE1_GAPS, TABLE1_PAPER_KMH, table1};
use tdsteer::model::scenario::{RunResult, ScenarioSpec, simulate};

fn run(v: Value) -> RunResult {
    let spec = ScenarioSpec::from_value(v)
        .and_then(|s| s.resolve())
        .expect("a valid spec");
    simulate(&spec).expect("the plant runs")
}

fn speeds(args: &[String], at: usize, lo: f64, hi: f64) -> Vec<f64> {
    let a = args.get(at).and_then(|s| s.parse().ok()).unwrap_or(lo);
    let b = args.get(at + 1).and_then(|s| s.parse().ok()).unwrap_or(hi);
    let n = (b - a).round() as usize;
    (0..=n).map(|i| a + i as f64).collect()
}

fn table2(args: &[String]) {
    let plant = args
        .get(1)
        .cloned()
        .unwrap_or_else(|| "fourteen_dof".into());
    let vs = speeds(args, 2, 40.0, 80.0);
    let rows: Vec<String> = vs
        .par_iter()
        .map(|&v| {
            let r = run(json!({"builtin": "multi_obstacle", "speed_kmh": v, "plant": plant}));
            let s = &r.summary;
            let c: Vec<String> = s
                .min_clearance
                .iter()
                .map(|(k, d)| format!("{k} {d:.3}"))
                .collect();
            let hit = s.collision.as_ref().map_or("pass".to_string(), |c| {
                format!("HIT {} {:.2}s", c.object, c.time)
            });
            format!(
                "{v:5.0} {hit:<22} sw_peak {:6.1} deg  y_end {:.3}  {}",
                s.max_steering_wheel_angle.to_degrees(),
                r.trace.last("y").unwrap_or(f64::NAN),
                c.join(" ")
            )
        })
        .collect();
    let hits = rows.iter().filter(|r| r.contains("HIT")).count();
    for r in &rows {
        println!("{r}");
    }
    println!("{plant}: {hits} of {} speeds collide", rows.len());
}

fn turn(args: &[String]) {
    let vs = speeds(args, 1, 30.0, 60.0);
    // An optional fourth argument: every driver's preview time T_p, s (default: the preset's).
    let preview: Option<f64> = args.get(3).and_then(|s| s.parse().ok());
    let presets = [
        "ideal",
        "table4_driver_1",
        "table4_driver_2",
        "table4_driver_3",
    ];
    let jobs: Vec<(&str, f64)> = presets
        .iter()
        .flat_map(|p| vs.iter().map(move |v| (*p, *v)))
        .collect();
    let ackermann = 2.6 * 16.0 / 34.0;
    let rows: Vec<(String, bool)> = jobs
        .par_iter()
        .map(|&(p, v)| {
            let mut driver = json!({"preset": p});
            if let Some(t) = preview {
                driver["preview_time"] = json!(t);
            }
            let r = run(json!({"builtin": "ninety_degree_turn", "speed_kmh": v,
                "driver": driver}));
            let s = &r.summary;
            let yaw = r.trace.last("yaw").unwrap_or(f64::NAN);
            let peak = s.max_steering_wheel_angle;
            let ok = !s.collided
                && (yaw - std::f64::consts::FRAC_PI_2).abs() < 0.3
                && peak >= 0.9 * ackermann
                && peak <= 150f64.to_radians();
            let hit = s.collision.as_ref().map_or("road".to_string(), |c| {
                format!("HIT {} {:.2}s", c.object, c.time)
            });
            (
                format!(
                    "{p:<16} {v:3.0} {} {hit:<22} yaw {:6.1} peak {:6.1}",
                    if ok { "ok  " } else { "FAIL" },
                    yaw.to_degrees(),
                    peak.to_degrees()
                ),
                ok,
            )
        })
        .collect();
    for (r, _) in &rows {
        println!("{r}");
    }
    let fails = rows.iter().filter(|r| !r.1).count();
    println!("turn: {fails} of {} runs fail the target", rows.len());
}

fn table1_cells(args: &[String]) {
    let plant = match args.get(1).map(String::as_str) {
        Some("single_track") => PlantKind::SingleTrack,
        _ => PlantKind::FourteenDof,
    };
    // An optional third argument: the ideal driver's preview time T_p, s (default 0).
    let preview: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0.0);
    let driver = serde_json::from_value(json!({"preview_time": preview})).expect("a driver");
    let settings = Settings {
        plant: Some(plant),
        driver: Some(driver),
        ..Settings::default()
    };
    let t = table1(&TightGap::default(), &settings, 20.0, 250.0, 1.0, None).expect("runs");
    let mut within = 0;
    for (gi, g) in TABLE1_GAPS.iter().enumerate() {
        let mut line = format!("{g:.1}:");
        for (di, dx) in TABLE1_DX.iter().enumerate() {
            let cell = t
                .cells
                .iter()
                .find(|c| c.gap == *g && c.dx == *dx)
                .expect("cell");
            let ours = cell.max_speed_kmh.unwrap_or(0.0);
            let paper = TABLE1_PAPER_KMH[gi][di];
            let ratio = ours / paper;
            if (ratio - 1.0).abs() <= 0.2 + 1e-12 {
                within += 1;
            }
            line.push_str(&format!(" {ours:.0}/{paper:.0} {ratio:.2} |"));
        }
        println!("{line}");
    }
    println!("within 20%: {within} of 20");
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("table2") => table2(&args),
        Some("turn") => turn(&args),
        Some("table1") => table1_cells(&args),
        _ => eprintln!("usage: obstacle_scan table2|turn|table1 ..."),
    }
}
