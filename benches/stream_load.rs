//! Load client of `GET /v1/sessions/{session}/stream`: N WebSocket streams, each sending
//! the benchmark snapshot (four obstacles, two road edges; tdsteer JSON, or with `--osi`
//! the OSI GroundTruth fixture as protobuf binary) at a fixed rate, its `time` advancing by
//! 1/rate. Latency is measured from each message's scheduled send time to its reply (a
//! stalled service is charged for the messages it delayed), after a warm-up. The schedule
//! is kept by one OS thread sleeping to each deadline ([`pace`]): tokio's timer rounds a
//! deadline up to its next millisecond tick, so a message sent on it left 0–1 ms late and
//! that lateness was counted in its round trip. How late each message was handed to its
//! socket (the client's own error) is printed beside the round trips. At the end
//! every stream's session is paged back and each reply's id must be there (no message
//! lost); the client's own CPU time (getrusage) is reported beside the wall time.
//!
//! Run against a service on a fresh database (benches/load/stream.sh does both):
//!
//! ```sh
//! cargo bench --bench stream_load -- --addr 127.0.0.1:18082 --streams 50 --rate 100 --seconds 30
//! ```

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashSet, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::{SinkExt, StreamExt};
use prost::Message as _;
use serde_json::{Value, json};
use tdsteer::service::osi::proto::{GroundTruth, Timestamp};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;

#[path = "common/client.rs"]
mod client;

#[derive(Debug, Clone)]
struct Options {
    addr: String,
    streams: usize,
    rate: f64,
    seconds: f64,
    warmup: f64,
    osi: bool,
    store: bool,
    run: String,
}

fn options() -> Options {
    let mut o = Options {
        addr: "127.0.0.1:18082".to_owned(),
        streams: 1,
        rate: 100.0,
        seconds: 30.0,
        warmup: 2.0,
        osi: false,
        store: true,
        run: format!("load-{}", std::process::id()),
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().unwrap_or_default();
        match arg.as_str() {
            "--addr" => o.addr = value(),
            "--streams" => o.streams = value().parse().unwrap_or(o.streams),
            "--rate" => o.rate = value().parse().unwrap_or(o.rate),
            "--seconds" => o.seconds = value().parse().unwrap_or(o.seconds),
            "--warmup" => o.warmup = value().parse().unwrap_or(o.warmup),
            "--run" => o.run = value(),
            "--osi" => o.osi = true,
            "--no-store" => o.store = false,
            // `cargo bench` appends `--bench`.
            _ => {}
        }
    }
    o
}

const FIXTURE: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/tests/fixtures/osi/four_obstacles_two_edges"
);

/// The k-th message of a stream.
fn message(o: &Options, json_template: &Value, osi_template: &GroundTruth, k: u64) -> Message {
    let time = k as f64 / o.rate;
    if o.osi {
        let mut gt = osi_template.clone();
        gt.timestamp = Some(Timestamp {
            seconds: Some(time.floor() as i64),
            nanos: Some(((time - time.floor()) * 1e9).round().min(999_999_999.0) as u32),
        });
        Message::binary(gt.encode_to_vec())
    } else {
        let mut body = json_template.clone();
        body["time"] = json!(time);
        Message::text(body.to_string())
    }
}

/// One stream's schedule: its first deadline, its period, how many messages, and where its
/// deadlines go.
struct Schedule {
    first: Instant,
    period: Duration,
    total: u64,
    due: mpsc::UnboundedSender<Instant>,
}

/// Send every stream its deadlines as they come, from this (OS) thread: `thread::sleep` is
/// a high-resolution timer, here with 1 µs of slack (PR_SET_TIMERSLACK; the default is
/// 50 µs). A deadline the thread missed is sent at once (a burst, as
/// `MissedTickBehavior::Burst` would).
fn pace(schedules: Vec<Schedule>) {
    client::tight_timer_slack();
    let mut next: BinaryHeap<Reverse<(Instant, usize, u64)>> = schedules
        .iter()
        .enumerate()
        .filter(|(_, s)| s.total > 0)
        .map(|(i, s)| Reverse((s.first, i, 0)))
        .collect();
    while let Some(Reverse((at, i, k))) = next.pop() {
        let now = Instant::now();
        if at > now {
            std::thread::sleep(at - now);
        }
        let schedule = &schedules[i];
        // A stream that ended early (its task failed) has dropped its receiver.
        if schedule.due.send(at).is_ok() && k + 1 < schedule.total {
            let k = k + 1;
            next.push(Reverse((
                schedule.first + schedule.period.mul_f64(k as f64),
                i,
                k,
            )));
        }
    }
}

struct StreamResult {
    session: String,
    latencies: Vec<Duration>,
    /// How late each message (after the warm-up) was handed to the socket.
    lateness: Vec<Duration>,
    ids: Vec<String>,
    errors: usize,
    sent: u64,
}

async fn run_stream(
    o: Arc<Options>,
    index: usize,
    start: Instant,
    mut due: mpsc::UnboundedReceiver<Instant>,
) -> anyhow::Result<StreamResult> {
    let session = format!("{}-{index}", o.run);
    let store = if o.store { "" } else { "?store=false" };
    let url = format!("ws://{}/v1/sessions/{session}/stream{store}", o.addr);
    // TCP_NODELAY: a message is one small write, sent at once rather than held by Nagle's
    // algorithm until the previous reply's ACK.
    let (socket, _) = tokio_tungstenite::connect_async_with_config(url, None, true).await?;
    let (mut sink, mut replies) = socket.split();
    let mut json_template: Value =
        serde_json::from_slice(&std::fs::read(format!("{FIXTURE}.expected.json"))?)?;
    if let Some(fields) = json_template.as_object_mut() {
        // The stream's session is the path's.
        fields.remove("session");
    }
    let osi_template = GroundTruth::decode(std::fs::read(format!("{FIXTURE}.osi.pb"))?.as_slice())?;
    let total = total_messages(&o);
    let scheduled: Arc<Mutex<VecDeque<Instant>>> = Arc::default();
    let warm = start + Duration::from_secs_f64(o.warmup);

    let sender = {
        let scheduled = Arc::clone(&scheduled);
        let o = Arc::clone(&o);
        tokio::spawn(async move {
            let mut lateness = Vec::with_capacity(total as usize);
            for k in 0..total {
                // Made before its deadline, so that its serialization is not charged.
                let m = message(&o, &json_template, &osi_template, k);
                let at = due
                    .recv()
                    .await
                    .ok_or_else(|| anyhow::anyhow!("the pacer stopped"))?;
                scheduled
                    .lock()
                    .map_err(|_| anyhow::anyhow!("poisoned"))?
                    .push_back(at);
                if at >= warm {
                    lateness.push(Instant::now().saturating_duration_since(at));
                }
                sink.send(m).await?;
            }
            anyhow::Ok((sink, lateness))
        })
    };
    let mut latencies = Vec::with_capacity(total as usize);
    let mut ids = Vec::with_capacity(total as usize);
    let mut errors = 0;
    for _ in 0..total {
        let reply = tokio::time::timeout(Duration::from_secs(30), replies.next())
            .await?
            .ok_or_else(|| anyhow::anyhow!("stream {index} closed"))??;
        let now = Instant::now();
        let at = scheduled
            .lock()
            .map_err(|_| anyhow::anyhow!("poisoned"))?
            .pop_front()
            .ok_or_else(|| anyhow::anyhow!("a reply before its message"))?;
        if at >= warm {
            latencies.push(now - at);
        }
        let body: Value = serde_json::from_str(reply.to_text()?)?;
        match body["id"].as_str() {
            Some(id) => ids.push(id.to_owned()),
            None if !o.store && body["steering_angle"].is_number() => {}
            None => errors += 1,
        }
    }
    let (mut sink, lateness) = sender.await??;
    sink.close().await.ok();
    Ok(StreamResult {
        session,
        latencies,
        lateness,
        ids,
        errors,
        sent: total,
    })
}

/// Every stored id of `session`, paged.
async fn stored_ids(
    client: &reqwest::Client,
    addr: &str,
    session: &str,
) -> anyhow::Result<HashSet<String>> {
    let mut ids = HashSet::new();
    let mut token: Option<String> = None;
    loop {
        let mut url = format!("http://{addr}/v1/sessions/{session}/evaluations?page_size=1000");
        if let Some(t) = &token {
            url.push_str(&format!("&page_token={t}"));
        }
        let page: Value = client.get(url).send().await?.json().await?;
        for e in page["evaluations"].as_array().into_iter().flatten() {
            if let Some(id) = e["id"].as_str() {
                ids.insert(id.to_owned());
            }
        }
        match page["next_page_token"].as_str() {
            Some(t) => token = Some(t.to_owned()),
            None => return Ok(ids),
        }
    }
}

/// Messages each stream sends.
fn total_messages(o: &Options) -> u64 {
    (o.seconds * o.rate).round() as u64
}

fn percentile(sorted: &[Duration], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * p).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i].as_secs_f64() * 1e3
}

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let o = Arc::new(options());
    println!(
        "== {} stream(s) at {} Hz for {} s ({} s warm-up), {}, {}, service {}",
        o.streams,
        o.rate,
        o.seconds,
        o.warmup,
        if o.osi {
            "OSI protobuf"
        } else {
            "tdsteer JSON"
        },
        if o.store { "stored" } else { "not stored" },
        o.addr
    );
    let cpu_before = client::cpu_seconds();
    let wall = Instant::now();
    let start = Instant::now() + Duration::from_millis(200);
    let period = Duration::from_secs_f64(1.0 / o.rate);
    let mut schedules = Vec::with_capacity(o.streams);
    let mut tasks = Vec::with_capacity(o.streams);
    for i in 0..o.streams {
        let (due, deadlines) = mpsc::unbounded_channel();
        schedules.push(Schedule {
            // Streams start spread over one period, as independent vehicles would.
            first: start + period.mul_f64(i as f64 / o.streams as f64),
            period,
            total: total_messages(&o),
            due,
        });
        tasks.push(tokio::spawn(run_stream(
            Arc::clone(&o),
            i,
            start,
            deadlines,
        )));
    }
    let pacer = std::thread::spawn(move || pace(schedules));
    let mut results = Vec::new();
    for task in tasks {
        results.push(task.await??);
    }
    let wall = wall.elapsed().as_secs_f64();
    let cpu = client::cpu_seconds() - cpu_before;
    pacer
        .join()
        .map_err(|_| anyhow::anyhow!("the pacer panicked"))?;

    let mut latencies: Vec<Duration> = results
        .iter()
        .flat_map(|r| r.latencies.iter().copied())
        .collect();
    latencies.sort();
    let sent: u64 = results.iter().map(|r| r.sent).sum();
    let replied: usize = results.iter().map(|r| r.ids.len()).sum();
    let errors: usize = results.iter().map(|r| r.errors).sum();
    println!(
        "messages {sent}, stored replies {replied}, error replies {errors}; measured {} after warm-up",
        latencies.len()
    );
    println!(
        "round trip ms: p50 {:.3}  p90 {:.3}  p99 {:.3}  p99.9 {:.3}  max {:.3}",
        percentile(&latencies, 0.50),
        percentile(&latencies, 0.90),
        percentile(&latencies, 0.99),
        percentile(&latencies, 0.999),
        latencies.last().map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    );
    let mut lateness: Vec<Duration> = results
        .iter()
        .flat_map(|r| r.lateness.iter().copied())
        .collect();
    lateness.sort();
    println!(
        "sent late by ms (client): p50 {:.3}  p99 {:.3}  max {:.3}",
        percentile(&lateness, 0.50),
        percentile(&lateness, 0.99),
        lateness.last().map_or(f64::NAN, |d| d.as_secs_f64() * 1e3)
    );
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "client CPU {cpu:.2} s over {wall:.2} s wall: {:.1} % of one core, {:.1} % of the machine's {cores}",
        100.0 * cpu / wall,
        100.0 * cpu / wall / cores as f64
    );

    if o.store {
        let client = reqwest::Client::new();
        let mut lost = 0;
        for r in &results {
            let stored = stored_ids(&client, &o.addr, &r.session).await?;
            lost += r.ids.iter().filter(|id| !stored.contains(*id)).count();
            if stored.len() != r.ids.len() {
                println!(
                    "{}: {} stored, {} replies",
                    r.session,
                    stored.len(),
                    r.ids.len()
                );
            }
        }
        println!("replies whose id is not readable afterwards: {lost}");
        if lost > 0 || errors > 0 {
            anyhow::bail!("{lost} lost, {errors} error replies");
        }
    }
    Ok(())
}
