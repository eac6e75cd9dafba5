//! Load client of `POST /v1/snapshots/assess` at a fixed rate: the benchmark snapshot (four
//! obstacles, two road edges, 4 s horizon, Table 4's driver 1, who collides, so that the
//! `intervene_by` search runs; stored unless `--no-store`), each request sent at its
//! scheduled time on its own task and its latency measured from that time (a stalled
//! service is charged for the requests it delayed), after a warm-up.
//!
//! The schedule is kept by one OS thread sleeping to each deadline ([`pace`]), as in
//! benches/stream_load.rs: tokio's timer rounds a deadline up to its next millisecond tick.
//! How late each request was handed to its task is printed beside the latencies (the
//! client's own error), and so are the phases the service reports in its `Server-Timing`
//! header (waiting for a thread, the model, encoding, storing), and the client's CPU time.
//!
//! Run against a service on a fresh database (benches/load/assess.sh does both):
//!
//! ```sh
//! cargo bench --bench assess_load -- --addr 127.0.0.1:18083 --rate 200 --seconds 30
//! ```

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde_json::json;
use tokio::sync::mpsc;

#[path = "common/client.rs"]
mod client;
#[path = "../tests/it/common/snapshot.rs"]
mod snapshot;

struct Options {
    addr: String,
    rate: f64,
    seconds: f64,
    warmup: f64,
    plant: String,
    store: bool,
}

fn options() -> Options {
    let mut o = Options {
        addr: "127.0.0.1:18083".to_owned(),
        rate: 200.0,
        seconds: 30.0,
        warmup: 2.0,
        plant: "single_track".to_owned(),
        store: true,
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
            "--no-store" => o.store = false,
            // `cargo bench` appends `--bench`.
            _ => {}
        }
    }
    o
}

/// The benchmark snapshot in session `assess-load` at 1 s, with the horizon, the plant,
/// the driver and whether it is stored.
fn body(o: &Options) -> Vec<u8> {
    let mut body = snapshot::four_obstacles_two_edges();
    let fields = body.as_object_mut().expect("the snapshot is an object");
    fields.insert("session".to_owned(), "assess-load".into());
    fields.insert("time".to_owned(), 1.0.into());
    fields.insert("horizon".to_owned(), 4.0.into());
    fields.insert("plant".to_owned(), o.plant.as_str().into());
    fields.insert("driver".to_owned(), json!({"preset": "table4_driver_1"}));
    fields.insert("store".to_owned(), o.store.into());
    body.to_string().into_bytes()
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn summary(mut v: Vec<f64>) -> String {
    v.sort_by(f64::total_cmp);
    format!(
        "p50 {:.2}, p90 {:.2}, p99 {:.2}, p99.9 {:.2}, max {:.2}",
        percentile(&v, 50.0),
        percentile(&v, 90.0),
        percentile(&v, 99.0),
        percentile(&v, 99.9),
        v.last().copied().unwrap_or(f64::NAN)
    )
}

/// Send the deadlines `first + k·period`, k < `total`, as they come, from this (OS) thread
/// (`thread::sleep` with 1 µs of timer slack); a missed one is sent at once.
fn pace(first: Instant, period: Duration, total: u64, due: mpsc::UnboundedSender<Instant>) {
    client::tight_timer_slack();
    for k in 0..total {
        let at = first + period.mul_f64(k as f64);
        let now = Instant::now();
        if at > now {
            std::thread::sleep(at - now);
        }
        if due.send(at).is_err() {
            return;
        }
    }
}

/// The `name;dur=ms` entries of a `Server-Timing` header.
fn server_timing(header: &str) -> Vec<(String, f64)> {
    header
        .split(',')
        .filter_map(|entry| {
            let mut parts = entry.trim().split(';');
            let name = parts.next()?.trim().to_owned();
            let ms = parts
                .find_map(|p| p.trim().strip_prefix("dur="))?
                .parse()
                .ok()?;
            Some((name, ms))
        })
        .collect()
}

#[derive(Default)]
struct Results {
    latencies: Vec<f64>,
    lateness: Vec<f64>,
    phases: BTreeMap<String, Vec<f64>>,
    /// Each measured request's latency and its server phases.
    requests: Vec<(f64, Vec<(String, f64)>)>,
    failures: u64,
}

/// The mean phases of the slowest 1 % of `requests`, and what the phases do not cover
/// (the HTTP exchange, the handler's parsing and validation, queueing for a runtime thread).
fn slowest(mut requests: Vec<(f64, Vec<(String, f64)>)>) -> String {
    requests.sort_by(|a, b| b.0.total_cmp(&a.0));
    let n = (requests.len() / 100).max(1).min(requests.len());
    let slow = &requests[..n];
    let mut sums: BTreeMap<&str, f64> = BTreeMap::new();
    let mut latency = 0.0;
    for (ms, phases) in slow {
        latency += ms;
        for (name, d) in phases {
            *sums.entry(name.as_str()).or_default() += d;
        }
    }
    let covered: f64 = sums.values().sum();
    let mut text = format!(
        "the slowest {n}: mean latency {:.2} ms;",
        latency / n as f64
    );
    for (name, sum) in &sums {
        text.push_str(&format!(" {name} {:.2}", sum / n as f64));
    }
    text.push_str(&format!(
        ", outside them {:.2} ms",
        (latency - covered) / n as f64
    ));
    text
}

#[tokio::main]
async fn main() {
    let o = options();
    let url = format!("http://{}/v1/snapshots/assess", o.addr);
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(256)
        .tcp_nodelay(true)
        .build()
        .expect("a client");
    let body = bytes::Bytes::from(body(&o));
    let results = Arc::new(Mutex::new(Results::default()));
    let period = Duration::from_secs_f64(1.0 / o.rate);
    let total = ((o.warmup + o.seconds) * o.rate) as u64;
    let start = Instant::now() + Duration::from_millis(100);
    let warm = start + Duration::from_secs_f64(o.warmup);
    let (tx, mut due) = mpsc::unbounded_channel();
    let pacer = std::thread::spawn(move || pace(start, period, total, tx));
    let cpu_before = client::cpu_seconds();
    let mut tasks = Vec::with_capacity(total as usize);
    while let Some(scheduled) = due.recv().await {
        let late = Instant::now().saturating_duration_since(scheduled);
        let (client, url, body) = (client.clone(), url.clone(), body.clone());
        let results = Arc::clone(&results);
        tasks.push(tokio::spawn(async move {
            let response = client
                .post(url)
                .header("content-type", "application/json")
                .body(body)
                .send()
                .await;
            let (ok, timing) = match response {
                Ok(r) => {
                    let timing = r
                        .headers()
                        .get("server-timing")
                        .and_then(|v| v.to_str().ok())
                        .map(server_timing)
                        .unwrap_or_default();
                    (r.status().is_success() && r.bytes().await.is_ok(), timing)
                }
                Err(_) => (false, Vec::new()),
            };
            let ms = scheduled.elapsed().as_secs_f64() * 1e3;
            let mut results = results.lock().expect("a lock");
            if !ok {
                results.failures += 1;
            } else if scheduled >= warm {
                results.latencies.push(ms);
                results.lateness.push(late.as_secs_f64() * 1e3);
                for (name, ms) in &timing {
                    results.phases.entry(name.clone()).or_default().push(*ms);
                }
                results.requests.push((ms, timing));
            }
        }));
    }
    for t in tasks {
        let _ = t.await;
    }
    let cpu = client::cpu_seconds() - cpu_before;
    pacer.join().expect("the pacer");
    let elapsed = start.elapsed().as_secs_f64();
    let results = std::mem::take(&mut *results.lock().expect("a lock"));
    println!(
        "plant {}, {}, offered {}/s for {} s (+{} s warm-up), {} measured, {} failed, {:.1} s; \
         client CPU {:.2} s ({:.0} % of a core)",
        o.plant,
        if o.store { "stored" } else { "not stored" },
        o.rate,
        o.seconds,
        o.warmup,
        results.latencies.len(),
        results.failures,
        elapsed,
        cpu,
        100.0 * cpu / elapsed
    );
    println!("latency ms: {}", summary(results.latencies));
    println!("sent late ms: {}", summary(results.lateness));
    for (name, values) in results.phases {
        println!("server {name} ms: {}", summary(values));
    }
    if !results.requests.is_empty() {
        println!("{}", slowest(results.requests));
    }
}
