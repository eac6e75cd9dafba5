//! Load client of `POST /v1/snapshots/assess` at a fixed rate: the benchmark snapshot (four
//! obstacles, two road edges, 4 s horizon, Table 4's driver 1, who collides, so that the
//! `intervene_by` search runs; stored), each request sent at its scheduled time on its own
//! task and its latency measured from that time (a stalled service is charged for the
//! requests it delayed), after a warm-up.
//!
//! Run against a service on a fresh database (benches/load/assess.sh does both):
//!
//! ```sh
//! cargo bench --bench assess_load -- --addr 127.0.0.1:18083 --rate 200 --seconds 30
//! ```

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::json;

#[path = "../tests/it/common/snapshot.rs"]
mod snapshot;

struct Options {
    addr: String,
    rate: f64,
    seconds: f64,
    warmup: f64,
    plant: String,
}

fn options() -> Options {
    let mut o = Options {
        addr: "127.0.0.1:18083".to_owned(),
        rate: 200.0,
        seconds: 30.0,
        warmup: 2.0,
        plant: "single_track".to_owned(),
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().unwrap_or_default();
        match arg.as_str() {
            "--addr" => o.addr = value(),
            "--rate" => o.rate = value().parse().unwrap_or(o.rate),
            "--seconds" => o.seconds = value().parse().unwrap_or(o.seconds),
            "--warmup" => o.warmup = value().parse().unwrap_or(o.warmup),
            "--plant" => o.plant = value(),
            // `cargo bench` appends `--bench`.
            _ => {}
        }
    }
    o
}

/// The benchmark snapshot in session `assess-load` at 1 s, with the horizon, the plant
/// and the driver.
fn body(plant: &str) -> Vec<u8> {
    let mut body = snapshot::four_obstacles_two_edges();
    let fields = body.as_object_mut().expect("the snapshot is an object");
    fields.insert("session".to_owned(), "assess-load".into());
    fields.insert("time".to_owned(), 1.0.into());
    fields.insert("horizon".to_owned(), 4.0.into());
    fields.insert("plant".to_owned(), plant.into());
    fields.insert("driver".to_owned(), json!({"preset": "table4_driver_1"}));
    body.to_string().into_bytes()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

#[tokio::main]
async fn main() {
    let o = options();
    let url = format!("http://{}/v1/snapshots/assess", o.addr);
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(256)
        .build()
        .expect("a client");
    let body = bytes::Bytes::from(body(&o.plant));
    let latencies = Arc::new(Mutex::new(Vec::new()));
    let failures = Arc::new(Mutex::new(0_u64));
    let period = Duration::from_secs_f64(1.0 / o.rate);
    let total = ((o.warmup + o.seconds) * o.rate) as u64;
    let warm = (o.warmup * o.rate) as u64;
    let start = Instant::now();
    let mut tasks = Vec::with_capacity(total as usize);
    for i in 0..total {
        let scheduled = start + period * i as u32;
        tokio::time::sleep_until(scheduled.into()).await;
        let (client, url, body) = (client.clone(), url.clone(), body.clone());
        let (latencies, failures) = (latencies.clone(), failures.clone());
        tasks.push(tokio::spawn(async move {
            let ok = match client
                .post(url)
                .header("content-type", "application/json")
                .body(body)
                .send()
                .await
            {
                Ok(r) => r.status().is_success() && r.bytes().await.is_ok(),
                Err(_) => false,
            };
            let ms = scheduled.elapsed().as_secs_f64() * 1e3;
            if !ok {
                *failures.lock().expect("a lock") += 1;
            } else if i >= warm {
                latencies.lock().expect("a lock").push(ms);
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let mut v = latencies.lock().expect("a lock").clone();
    v.sort_by(f64::total_cmp);
    let elapsed = start.elapsed().as_secs_f64();
    println!(
        "plant {}, offered {}/s for {} s (+{} s warm-up), {} measured, {} failed, {:.1} s",
        o.plant,
        o.rate,
        o.seconds,
        o.warmup,
        v.len(),
        failures.lock().expect("a lock"),
        elapsed
    );
    println!(
        "latency ms: p50 {:.2}, p90 {:.2}, p99 {:.2}, p99.9 {:.2}, max {:.2}",
        percentile(&v, 50.0),
        percentile(&v, 90.0),
        percentile(&v, 99.0),
        percentile(&v, 99.9),
        v.last().copied().unwrap_or(f64::NAN)
    );
}
