//! Speed and memory of the fitting pipeline: a 60 s log at 100 Hz fitted (no closed-loop
//! replay), and a 1,000,000-row CSV streamed from a generator, parsed, validated and fitted.
//! The peak resident set size after the large case is printed (Linux `VmHWM`).

use std::io::Read;

use criterion::{Criterion, criterion_group, criterion_main};
use tdsteer::model::fitting::synthetic::{
    SideProfile, StraightRoad, SyntheticModel, driver_series, generate_log,
};
use tdsteer::model::fitting::{self, Environment, FitOptions, Log};
use tdsteer::model::types::DriverParameters;

const SPEED: f64 = 60.0 / 3.6;

fn world() -> SyntheticModel {
    SyntheticModel {
        speed: SPEED,
        right: Some(SideProfile {
            base: 0.0,
            peak: 1.6,
            centre: 5.0,
            width: 1.2,
            gain: 0.012,
            gain_variation: 0.3,
        }),
        left: Some(SideProfile {
            base: 0.0,
            peak: 1.2,
            centre: 11.0,
            width: 1.0,
            gain: 0.01,
            gain_variation: 0.2,
        }),
    }
}

fn truth() -> DriverParameters {
    DriverParameters {
        sensitivity_gain: 0.73,
        min_difficulty: 0.52,
        max_steering_wheel_rate: Some(101f64.to_radians()),
        preview_time: 0.0,
    }
}

/// A CSV log of `rows` rows at 100 Hz produced on the fly (the bytes never exist at once):
/// the synthetic driver's 16 s period (`series`, one angle per T_s = 1/24 s) repeated, linearly
/// interpolated, with a small deterministic wobble standing in for noise.
struct CsvGenerator<'a> {
    rows: usize,
    next: usize,
    line: Vec<u8>,
    pos: usize,
    series: &'a [f64],
}

impl<'a> CsvGenerator<'a> {
    fn new(rows: usize, series: &'a [f64]) -> Self {
        Self {
            rows,
            next: 0,
            line: b"t,x,y,yaw,vx,vy,yaw_rate,steering_wheel_angle,comment\n".to_vec(),
            pos: 0,
            series,
        }
    }
}

impl Read for CsvGenerator<'_> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut written = 0;
        while written < buf.len() {
            if self.pos == self.line.len() {
                if self.next == self.rows {
                    break;
                }
                let t = self.next as f64 * 0.01;
                let steps = (self.series.len() - 1) as f64;
                let tau = (t * 24.0).rem_euclid(steps);
                let k = (tau.floor() as usize).min(self.series.len() - 2);
                let f = tau - k as f64;
                let wobble = 0.002 * ((self.next * 7919 % 13) as f64 - 6.0) / 6.0;
                let swa = self.series[k] + f * (self.series[k + 1] - self.series[k]) + wobble;
                self.line.clear();
                use std::io::Write;
                writeln!(self.line, "{t},{},0,0,{SPEED},0,0,{swa},ok", SPEED * t)
                    .expect("writing to a Vec");
                self.pos = 0;
                self.next += 1;
            }
            let n = (self.line.len() - self.pos).min(buf.len() - written);
            buf[written..written + n].copy_from_slice(&self.line[self.pos..self.pos + n]);
            self.pos += n;
            written += n;
        }
        Ok(written)
    }
}

fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// A world whose difficulty repeats every 16 s, so a long log keeps informing the fit.
struct Periodic(SyntheticModel, f64);

impl fitting::SnapshotModel for Periodic {
    fn evaluate(
        &self,
        s: &tdsteer::model::snapshot::Snapshot,
    ) -> tdsteer::model::snapshot::Evaluation {
        let mut s = s.clone();
        let t = s.ego.position.x / self.0.speed;
        s.ego.position.x = t.rem_euclid(self.1) * self.0.speed;
        self.0.evaluate(&s)
    }
}

fn bench(c: &mut Criterion) {
    let env = StraightRoad::new(4.0, 1.0e7, 1.0 / 24.0);
    let model = world();
    // 60 s at 100 Hz: generate at T_s = 1/100 s with the same world, then fit at T_s = 1/24.
    let env_100 = StraightRoad::new(4.0, 1.0e7, 0.01);
    let log_60s = generate_log(&model, &env_100, &truth(), 6000, 1, 0.3, 1);
    assert_eq!(log_60s.len(), 6001);
    let mut group = c.benchmark_group("fitting");
    group.sample_size(20);
    group.bench_function("fit_60s_100hz", |b| {
        b.iter(|| {
            let logs: Vec<(Log, &dyn Environment)> = vec![(log_60s.clone(), &env)];
            fitting::fit_with(&logs, &FitOptions::default(), &model, None).expect("fits")
        })
    });
    // A periodic world: equal bumps on both sides, so the wheel comes back to zero each period.
    let symmetric = SyntheticModel {
        left: model.right.map(|p| SideProfile {
            centre: 11.0,
            gain_variation: 0.0,
            ..p
        }),
        right: model.right.map(|p| SideProfile {
            gain_variation: 0.0,
            ..p
        }),
        ..model
    };
    let series = driver_series(&symmetric, &env, &truth(), 16 * 24);
    let periodic = Periodic(symmetric, 16.0);
    let log = Log::from_csv(CsvGenerator::new(1_000_000, &series), 2_000_000).expect("parses");
    let logs: Vec<(Log, &dyn Environment)> = vec![(log, &env)];
    match fitting::fit_with(&logs, &FitOptions::default(), &periodic, None) {
        Ok(r) => println!(
            "1M rows: K_sen {:.4}, TD_min {:.4}, rate {:.1} deg/s, {:?}, steps {:?}",
            r.parameters.sensitivity_gain,
            r.parameters.min_difficulty,
            r.max_steering_wheel_rate.selected.to_degrees(),
            r.status,
            r.samples
        ),
        Err(e) => println!("1M rows: fit failed: {e}"),
    }
    drop(logs);
    group.sample_size(10);
    group.bench_function("parse_csv_1m_rows", |b| {
        b.iter(|| Log::from_csv(CsvGenerator::new(1_000_000, &series), 2_000_000).expect("parses"))
    });
    group.bench_function("parse_and_fit_csv_1m_rows", |b| {
        b.iter(|| {
            let log =
                Log::from_csv(CsvGenerator::new(1_000_000, &series), 2_000_000).expect("parses");
            let logs: Vec<(Log, &dyn Environment)> = vec![(log, &env)];
            fitting::fit_with(&logs, &FitOptions::default(), &periodic, None)
        })
    });
    group.finish();
    if let Some(mb) = peak_rss_mb() {
        println!("peak resident set size of the bench process: {mb:.1} MB");
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
