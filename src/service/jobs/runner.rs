//! Executing one run of a job (blocking, CPU-bound: call it off the async runtime), and
//! the stored form of its trace.
//!
//! Traces are stored as gzip'd CSV. CSV because it is what the trace endpoint and the CLI's
//! trace.csv give, so a CSV download is a plain streaming inflate with no re-formatting;
//! gzip because the columns of floats shrink several-fold at the default level (cheap next
//! to the simulation; flate2's zlib-rs backend compresses poorly at level 1), and, unlike raw deflate, it carries a CRC-32 that catches a corrupt
//! blob, and a blob copied out of the database is a `.csv.gz` any tool reads.

use rayon::prelude::*;
use serde_json::{Value, json};

use super::plan::RunWork;
use super::queue::RunOutput;
use crate::model::scenario::table1::summarise_scan;
use crate::model::scenario::{RunResult, ScenarioSpec, Trace, simulate};
pub use crate::service::store::codec::{decode_trace_csv, encode_trace};

/// Parse the CSV of [`Trace::to_csv`] back into a trace.
pub fn parse_trace_csv(csv: &str) -> Result<Trace, String> {
    let mut lines = csv.lines();
    let header = lines.next().ok_or("an empty trace")?;
    let mut trace = Trace::new(header.split(',').map(str::to_owned).collect());
    let mut row = Vec::with_capacity(trace.columns.len());
    for (n, line) in lines.enumerate() {
        row.clear();
        for field in line.split(',') {
            row.push(
                field
                    .parse::<f64>()
                    .map_err(|e| format!("trace row {n}: {field:?}: {e}"))?,
            );
        }
        if row.len() != trace.columns.len() {
            return Err(format!("trace row {n} has {} fields", row.len()));
        }
        trace.push_row(&row);
    }
    Ok(trace)
}

fn simulate_value(spec: Value) -> Result<RunResult, String> {
    let spec = ScenarioSpec::from_value(spec).map_err(|e| e.to_string())?;
    let resolved = spec.resolve().map_err(|e| e.to_string())?;
    simulate(&resolved).map_err(|e| e.to_string())
}

/// Run `work`: a scenario, or a scan of every speed (in parallel on the rayon pool, as
/// `tdsteer table1` does) followed by the run of the traced speed.
///
/// A scan's summary is that of its traced run, the last collision-free speed before the
/// first collision (the lowest speed when even that collides), with the scan's
/// `max_speed_kmh`, `first_collision_kmh`, `windows_kmh`, `speeds_scanned` and
/// `traced_speed_kmh` added.
pub fn execute(work: &RunWork) -> Result<RunOutput, String> {
    let (result, extra) = match work {
        RunWork::Scenario { spec, .. } => (simulate_value(spec.clone())?, None),
        RunWork::MaxSpeed { .. } => {
            let speeds = work.speeds();
            let outcomes: Result<Vec<(f64, bool)>, String> = speeds
                .par_iter()
                .map(|&v| Ok((v, simulate_value(work.spec_at(Some(v)))?.summary.collided)))
                .collect();
            let scan = summarise_scan(&outcomes?);
            let traced = scan
                .max_speed_kmh
                .or_else(|| speeds.first().copied())
                .ok_or("a scan of no speeds")?;
            // Re-running one speed (1 of the scan's runs) is cheaper than keeping every
            // trace of the scan in memory; the simulation is deterministic.
            let result = simulate_value(work.spec_at(Some(traced)))?;
            let extra = json!({
                "max_speed_kmh": scan.max_speed_kmh,
                "first_collision_kmh": scan.first_collision_kmh,
                "windows_kmh": scan.windows_kmh,
                "speeds_scanned": speeds.len(),
                "traced_speed_kmh": traced,
            });
            (result, Some(extra))
        }
    };
    let mut summary = serde_json::to_value(&result.summary)
        .map_err(|e| format!("cannot serialize a summary: {e}"))?;
    if let (Value::Object(map), Some(Value::Object(extra))) = (&mut summary, extra) {
        map.extend(extra);
    }
    Ok(RunOutput {
        summary: summary.to_string(),
        trace_gz: encode_trace(&result.trace),
        trace_rows: result.trace.len() as u64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::scenario::table1::speed_grid;

    #[test]
    fn trace_round_trips_through_gzip_csv() {
        let mut trace = Trace::new(vec!["t".into(), "x".into(), "y".into()]);
        for k in 0..500 {
            let t = k as f64 * 0.05;
            trace.push_row(&[t, 20.0 * t, (t * 0.3).sin() * 1e-7]);
        }
        let gz = encode_trace(&trace);
        let csv = decode_trace_csv(&gz).expect("inflates");
        assert_eq!(csv, trace.to_csv());
        assert!(gz.len() * 2 < csv.len(), "{} of {}", gz.len(), csv.len());
        assert_eq!(parse_trace_csv(&csv).expect("parses"), trace);
        assert!(decode_trace_csv(b"not gzip").is_err());
        assert!(parse_trace_csv("t,x\n1,2\n3\n").is_err());
    }

    #[test]
    fn a_scan_reports_the_cli_scan_and_traces_the_last_free_speed() {
        let spec = json!({"builtin": "tight_gap", "gap": 0.2, "dx": 20.0});
        let work = RunWork::MaxSpeed {
            spec: spec.clone(),
            vary: Default::default(),
            speed_field: "speed_kmh".into(),
            min_kmh: 20.0,
            max_kmh: 80.0,
            resolution_kmh: 10.0,
        };
        let out = execute(&work).expect("runs");
        let summary: Value = serde_json::from_str(&out.summary).expect("JSON");
        // The same scan through the model's own function.
        let expected = crate::model::scenario::max_speed_scan(
            |v| {
                let mut s = spec.clone();
                s["speed_kmh"] = json!(v);
                ScenarioSpec::from_value(s)?.resolve()
            },
            20.0,
            80.0,
            10.0,
        )
        .expect("scans");
        assert_eq!(summary["max_speed_kmh"], json!(expected.max_speed_kmh));
        assert_eq!(summary["windows_kmh"], json!(expected.windows_kmh));
        assert_eq!(
            summary["speeds_scanned"],
            json!(speed_grid(20.0, 80.0, 10.0).len())
        );
        let traced = summary["traced_speed_kmh"].as_f64().expect("a speed");
        assert_eq!(
            summary["scenario"]["ego"]["speed_kmh"].as_f64(),
            Some(traced)
        );
        if expected.max_speed_kmh.is_some() {
            assert_eq!(summary["collided"], json!(false));
        }
        assert!(out.trace_rows > 0);
    }
}
