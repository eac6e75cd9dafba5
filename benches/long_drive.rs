//! The long log of issue 13's service target: one continuous closed-loop drive of 10,000 s
//! on a winding road, written once as a 100 Hz CSV log (1,000,000 rows) and its environment
//! spec, for `benches/load/fit_1m.sh`. Not a repeated trace: the road is a seeded sequence of
//! straights and arcs (radius 60–400 m, 15–90° each, left and right), about 83 km long,
//! and Table 4's driver 3 with the declared preview drives all of it at 30 km/h on the 14-DOF
//! in one simulation, so every row is a different state.
//!
//! The road keeps its heading within ±75° of +x, so x only grows along it and it never
//! crosses itself (no far edge comes near the car). Its two edges are offset 4 m each side
//! of the centreline (an 8 m road, as the built-in turn's), with a point every 5° of arc and
//! at each straight's ends (at most 10,000 points an edge, the spec's bound).
//!
//! The scenario spec caps `duration` at 600 s; the generator sets the resolved scenario's
//! duration itself (the model has no such bound). Usage: `cargo bench --bench long_drive --
//! DIR`, or from the warm test binary `TDSTEER_LONG_DRIVE_DIR=DIR cargo test --release
//! --test it long_drive -- --ignored --nocapture`. Writes DIR/log.csv and DIR/environment.json.
//! `cargo bench --bench long_drive -- fit DIR [ROWS] [closed]` parses and fits the log (or its
//! first ROWS rows) without HTTP, printing the phases and the peak RSS ([`fit`]).

use std::io::Write as _;

use serde_json::{Value, json};
use tdsteer::model::fitting::SteeringTiming;
use tdsteer::model::fitting::synthetic::Gaussian;
use tdsteer::model::scenario::export::{LogExport, export_log};
use tdsteer::model::scenario::{ScenarioSpec, simulate};
use tdsteer::model::types::DriverPreset;

/// Speed, km/h.
pub const SPEED_KMH: f64 = 30.0;
/// Duration, s.
pub const DURATION: f64 = 10_000.0;
/// Log rate, Hz.
pub const RATE_HZ: f64 = 100.0;
/// Half the road's width, m.
const HALF_WIDTH: f64 = 4.0;

/// The centreline and its left and right edges, from `seed`.
pub fn road(seed: u64) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let mut g = Gaussian::new(seed);
    let length = 1.05 * DURATION * SPEED_KMH / 3.6 + 200.0;
    let (mut x, mut y, mut heading) = (-50.0f64, 0.0f64, 0.0f64);
    let mut left = Vec::new();
    let mut right = Vec::new();
    let mut push = |x: f64, y: f64, h: f64| {
        let (nx, ny) = (-h.sin(), h.cos());
        left.push([x + HALF_WIDTH * nx, y + HALF_WIDTH * ny]);
        right.push([x - HALF_WIDTH * nx, y - HALF_WIDTH * ny]);
    };
    push(x, y, heading);
    let mut travelled = 0.0;
    // The first straight lets the driver settle.
    let mut straight = 150.0;
    while travelled < length {
        x += straight * heading.cos();
        y += straight * heading.sin();
        travelled += straight;
        push(x, y, heading);
        // An arc: a radius, an angle, a side that keeps the heading within ±75°.
        let radius = 60.0 + 340.0 * g.uniform();
        let angle = (15.0 + 75.0 * g.uniform()).to_radians();
        let limit = 75f64.to_radians();
        let mut sign = if g.uniform() < 0.5 { 1.0 } else { -1.0 };
        if (heading + sign * angle).abs() > limit {
            sign = -sign;
        }
        let steps = (angle.to_degrees() / 5.0).ceil().max(1.0) as usize;
        let (cx, cy) = (
            x - sign * radius * heading.sin(),
            y + sign * radius * heading.cos(),
        );
        for k in 1..=steps {
            let h = heading + sign * angle * k as f64 / steps as f64;
            let px = cx + sign * radius * h.sin();
            let py = cy - sign * radius * h.cos();
            push(px, py, h);
        }
        heading += sign * angle;
        x = cx + sign * radius * heading.sin();
        y = cy - sign * radius * heading.cos();
        travelled += radius * angle;
        straight = 20.0 + 180.0 * g.uniform();
    }
    (left, right)
}

/// The environment spec: the road as a custom scene, the ego on the centreline at its start.
pub fn environment(seed: u64) -> Value {
    let (left, right) = road(seed);
    json!({
        "ego": {"position": [0.0, 0.0], "yaw": 0.0, "speed_kmh": SPEED_KMH},
        "road_edges": [
            {"id": "left", "side": "left", "points": left},
            {"id": "right", "side": "right", "points": right},
        ],
        "duration": 600.0,
    })
}

/// Simulate the drive and write DIR/log.csv (the eight log columns at 100 Hz, the command
/// made at each row's time) and DIR/environment.json. Returns the rows written.
pub fn write(dir: &str, seed: u64) -> usize {
    let env = environment(seed);
    let mut spec = env.clone();
    spec["driver"] = json!({"preset": "table4_driver_3"});
    spec["trace_step"] = json!(1.0 / 120.0);
    let mut s = ScenarioSpec::from_value(spec)
        .and_then(|s| s.resolve())
        .expect("the drive's spec is valid");
    s.duration = DURATION;
    assert_eq!(s.driver, DriverPreset::Table4Driver3.parameters());
    let started = std::time::Instant::now();
    let run = simulate(&s).expect("the drive runs");
    let peak = run.summary.max_steering_wheel_angle.to_degrees();
    assert!(
        !run.summary.collided,
        "the driver leaves the road: {:?}",
        run.summary.collision
    );
    // The trace five rows a driver step; the log at 100 Hz from it by the exporter (the
    // states interpolated, the angle commanded at each row's time).
    let how = LogExport {
        rate_hz: RATE_HZ,
        timing: SteeringTiming::Commanded,
        accelerations: false,
        noise_deg: 0.0,
        jitter: 0.0,
        seed,
    };
    let log = export_log(&run.trace, &how).expect("an exported trace is a valid log");
    drop(run);
    std::fs::create_dir_all(dir).expect("the directory");
    let file = std::fs::File::create(format!("{dir}/log.csv")).expect("log.csv");
    let mut out = std::io::BufWriter::new(file);
    writeln!(out, "t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle").expect("written");
    for i in 0..log.len() {
        let s = log.sample(i);
        writeln!(
            out,
            "{:.2},{:.4},{:.4},{:.7},{:.5},{:.5},{:.7},{:.7}",
            s.t, s.x, s.y, s.yaw, s.vx, s.vy, s.yaw_rate, s.steering_wheel_angle
        )
        .expect("written");
    }
    out.flush().expect("flushed");
    let text = serde_json::to_string(&env).expect("JSON");
    std::fs::write(format!("{dir}/environment.json"), text).expect("written");
    let last = log.sample(log.len() - 1);
    println!(
        "long drive: {} rows, {:.2} s, simulated and written in {:.1} s; x from 0 to {:.0} m; \
         peak steering wheel {peak:.0}°",
        log.len(),
        last.t,
        started.elapsed().as_secs_f64(),
        last.x,
    );
    log.len()
}

/// Peak resident set size of this process so far (Linux `VmHWM`), MB.
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// Parse DIR/log.csv (all of it, streamed from the file, or only its first `rows` rows) and
/// fit it in DIR/environment.json as the service does (`fit_scenario_logs`: align, resample,
/// the T_p profile, estimate, the open-loop replay), the closed-loop replay only when
/// `closed_loop`; prints each phase's time, the peak RSS after the parse and after the fit,
/// and the fitted driver. The service's own path is `benches/load/fit_1m.sh`; this one has no
/// HTTP, no storage, and can take a cut of the log for profiling.
pub fn fit(dir: &str, rows: Option<usize>, closed_loop: bool) {
    use std::io::Read as _;
    use tdsteer::model::fitting::{FitOptions, Log};
    use tdsteer::model::scenario::replay::fit_scenario_logs_with;
    let text = std::fs::read_to_string(format!("{dir}/environment.json")).expect("environment");
    let (_, env) = tdsteer::fit::parse_environment_text(&text).expect("a valid environment");
    let path = format!("{dir}/log.csv");
    let started = std::time::Instant::now();
    let log = match rows {
        None => {
            let file = std::fs::File::open(&path).expect("log.csv");
            Log::from_csv(std::io::BufReader::new(file), 2_000_000)
        }
        Some(n) => {
            // The header and the first n rows (a cut small enough to hold).
            let mut bytes = Vec::new();
            std::fs::File::open(&path)
                .expect("log.csv")
                .read_to_end(&mut bytes)
                .expect("read");
            let end = bytes
                .iter()
                .enumerate()
                .filter(|(_, b)| **b == b'\n')
                .nth(n)
                .map_or(bytes.len(), |(i, _)| i + 1);
            bytes.truncate(end);
            Log::from_csv(bytes.as_slice(), 2_000_000)
        }
    }
    .expect("the log parses");
    let parsed = started.elapsed().as_secs_f64();
    let rss_parsed = peak_rss_mb();
    let len = log.len();
    let fitted = fit_scenario_logs_with(vec![(log, &env)], &FitOptions::default(), closed_loop)
        .expect("the log fits");
    let total = started.elapsed().as_secs_f64();
    let r = &fitted.result;
    let p = &r.parameters;
    println!(
        "long drive fit: {len} rows; parse {parsed:.3} s, phases {:.3?} s ([estimate, open-loop \
         replay, closed-loop replay]), total {total:.3} s; VmHWM {:.1} MB after the parse, \
         {:.1} MB after the fit",
        fitted.phase_seconds,
        rss_parsed.unwrap_or(f64::NAN),
        peak_rss_mb().unwrap_or(f64::NAN),
    );
    println!(
        "  K_sen {:?}, TD_min {:?}, rate {:?}, T_p {:?} ± {:?} (stride {}), steps {:?}, \
         open-loop corr {:?}, mean |e| {:.4} deg, closed loop {:?}",
        p.sensitivity_gain,
        p.min_difficulty,
        p.max_steering_wheel_rate,
        r.preview.preview_time,
        r.preview.uncertainty,
        r.preview.profile_stride,
        r.samples,
        r.open_loop.correlation,
        r.open_loop.mean_abs_error_deg,
        r.closed_loop.map(|c| (c.correlation, c.mean_abs_error_deg)),
    );
}

/// `cargo bench --bench long_drive -- DIR` writes the log; `-- fit DIR [ROWS] [closed]`
/// fits it (or its first ROWS rows), with the closed-loop replay when `closed` is given.
#[allow(dead_code)]
fn main() {
    let args: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    if args.first().map(String::as_str) == Some("fit") {
        let dir = args.get(1).map_or("target/long_drive", String::as_str);
        let rows = args.get(2).and_then(|r| r.parse().ok());
        let closed = args.iter().any(|a| a == "closed");
        fit(dir, rows, closed);
        return;
    }
    let dir = args
        .first()
        .cloned()
        .unwrap_or_else(|| "target/long_drive".to_owned());
    write(&dir, 7);
}
