//! The PostgreSQL job queue (issue 15's targets), against a real server started here as the
//! tests start theirs (tests/it/common/postgres.rs; as `nobody` when run as root).
//!
//! `cargo bench --bench pg_queue -- overhead`: the queue's cost per run as a worker sees
//! it, measured over 2,000 runs by one claimer, two ways interleaved twice: (a) one claim,
//! one heartbeat and one completion (a 2 kB gzip'd trace), each one database round trip;
//! (b) as the worker does it, one heartbeat and one completion that claims the next run in
//! its statement (`JobQueue::complete_and_claim`). Each with the server's WAL syncs per run
//! (`pg_stat_wal`), and with one heartbeat per run as measured and with the heartbeats a
//! worker really sends (one per heartbeat period of 10 s while the run lasts, so the run's
//! time here / 10 s of them per run). Target: ≤ 1 ms per run.
//!
//! `cargo bench --bench pg_queue -- sweep`: a 2,000-run tight-gap sweep through HTTP, with
//! the same two simulation threads on both sides, interleaved A/B/A/B: (A) PostgreSQL jobs,
//! `serve --workers 0` and two `tdsteer worker --threads 1` processes; (B) one SQLite
//! `serve --workers 2`. Target: A within 15 % of B. `TDSTEER_BENCH_SWEEP_RUNS` and
//! `TDSTEER_BENCH_ROUNDS` change the size (defaults 2000 and 2).
//!
//! Both print their figures as text (no criterion: a sample is seconds of real processes).

#[path = "../tests/it/common/postgres.rs"]
#[allow(dead_code)]
mod postgres_server;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use postgres_server::PgServer;
use serde_json::{Value, json};
use tdsteer::service::jobs::RunWork;
use tdsteer::service::jobs::pg_queue::PgJobQueue;
use tdsteer::service::jobs::queue::{JobQueue, NewJob, RunOutput};
use tdsteer::service::jobs::runner;
use tdsteer::service::store::postgres;

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

fn uptime() -> String {
    std::fs::read_to_string("/proc/loadavg").unwrap_or_default()
}

/// Mean seconds of one run of `work` on this thread (the simulation alone, as a worker's
/// simulation thread runs it).
fn run_seconds(work: &RunWork) -> f64 {
    let n = 20;
    let started = Instant::now();
    for _ in 0..n {
        runner::execute(work).expect("the run succeeds");
    }
    started.elapsed().as_secs_f64() / f64::from(n)
}

/// WAL syncs of the server so far (`pg_stat_wal`, PostgreSQL 14+), or `None`.
async fn wal_syncs(pool: &sqlx::PgPool) -> Option<i64> {
    sqlx::query_scalar("SELECT wal_sync FROM pg_stat_wal")
        .fetch_one(pool)
        .await
        .ok()
}

async fn overhead(pg: &PgServer) {
    let runs = 2000;
    let heartbeat_period = Duration::from_secs(10);
    let pool = postgres::connect(&pg.url(), postgres::DEFAULT_SCHEMA, 4)
        .await
        .expect("connects");
    let q = PgJobQueue::new(pool.clone(), Duration::from_secs(30), heartbeat_period);
    let work: RunWork = serde_json::from_value(json!({
        "kind": "scenario",
        "spec": {"builtin": "tight_gap", "gap": 0.6, "dx": 30.0, "speed_kmh": 60.0},
    }))
    .expect("a run");
    let run_s = run_seconds(&work);
    let job = NewJob {
        id: uuid::Uuid::now_v7(),
        idempotency_key: None,
        request_hash: [0; 32],
        runs: vec![work; runs],
        created_at_ms: 0,
    };
    let output = RunOutput {
        summary: "{\"collided\":false}".into(),
        trace_gz: (0..2048u32).map(|i| (i * 7919 % 251) as u8).collect(),
        trace_rows: 400,
    };
    let per = |d: Duration| d.as_secs_f64() * 1e3 / runs as f64;
    // A worker renews a lease once per heartbeat period while the run lasts, and not at all
    // for a run shorter than the period (its claim set the lease).
    let beats_per_run = run_s / heartbeat_period.as_secs_f64();
    println!(
        "a run of this work takes {:.2} ms here, so {beats_per_run:.5} heartbeats per run at a \
         {} s period",
        run_s * 1e3,
        heartbeat_period.as_secs()
    );
    // Two rounds of each way, interleaved: (a) a claim, a heartbeat and a completion, three
    // round trips; (b) as a worker runs since the fold: a heartbeat, then the completion
    // that also claims the next run (`complete_and_claim`), two round trips.
    for round in 0..2 {
        let mut fresh = job.clone();
        fresh.id = uuid::Uuid::now_v7();
        q.submit(fresh, u64::MAX).await.expect("submits");
        let (mut claim_t, mut beat_t, mut done_t) =
            (Duration::ZERO, Duration::ZERO, Duration::ZERO);
        let syncs_before = wal_syncs(&pool).await;
        let started = Instant::now();
        for _ in 0..runs {
            let t = Instant::now();
            let c = q.claim_next().await.expect("claims").expect("a run");
            claim_t += t.elapsed();
            let t = Instant::now();
            assert!(q.heartbeat(&c).await.expect("renews"));
            beat_t += t.elapsed();
            let t = Instant::now();
            assert!(q.complete_run(&c, output.clone()).await.expect("stores"));
            done_t += t.elapsed();
        }
        let total = started.elapsed();
        let syncs = syncs_per_run(&pool, syncs_before, runs).await;
        println!(
            "round {round} (a) claim, heartbeat, complete: {runs} runs, per run {:.3} ms (claim \
             {:.3}, heartbeat {:.3}, complete {:.3}); with the heartbeats a worker sends {:.3} \
             ms; WAL syncs per run {syncs}; load {}",
            per(total),
            per(claim_t),
            per(beat_t),
            per(done_t),
            per(claim_t) + per(done_t) + beats_per_run * per(beat_t),
            uptime().trim()
        );

        let mut fresh = job.clone();
        fresh.id = uuid::Uuid::now_v7();
        q.submit(fresh, u64::MAX).await.expect("submits");
        let (mut beat_t, mut fold_t) = (Duration::ZERO, Duration::ZERO);
        let syncs_before = wal_syncs(&pool).await;
        let started = Instant::now();
        let t = Instant::now();
        let mut next = q.claim_next().await.expect("claims");
        let claim_t = t.elapsed();
        let mut done = 0;
        while let Some(c) = next {
            let t = Instant::now();
            assert!(q.heartbeat(&c).await.expect("renews"));
            beat_t += t.elapsed();
            let t = Instant::now();
            let (held, claimed) = q
                .complete_and_claim(&c, output.clone())
                .await
                .expect("stores");
            fold_t += t.elapsed();
            assert!(held);
            done += 1;
            next = claimed;
        }
        assert_eq!(done, runs, "every run claimed by a fold");
        let total = started.elapsed();
        let syncs = syncs_per_run(&pool, syncs_before, runs).await;
        println!(
            "round {round} (b) heartbeat, complete and claim: {runs} runs, per run {:.3} ms \
             (first claim {:.3} ms in all, heartbeat {:.3}, complete and claim {:.3}); with the \
             heartbeats a worker sends {:.3} ms; WAL syncs per run {syncs}; load {}",
            per(total),
            claim_t.as_secs_f64() * 1e3,
            per(beat_t),
            per(fold_t),
            per(claim_t) + per(fold_t) + beats_per_run * per(beat_t),
            uptime().trim()
        );
    }
}

/// WAL syncs per run since `before`, as text.
async fn syncs_per_run(pool: &sqlx::PgPool, before: Option<i64>, runs: usize) -> String {
    match (before, wal_syncs(pool).await) {
        (Some(a), Some(b)) => format!("{:.2}", (b - a) as f64 / runs as f64),
        _ => "unknown".to_owned(),
    }
}

struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn(args: &[&str]) -> Proc {
    Proc(
        Command::new(env!("CARGO_BIN_EXE_tdsteer"))
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the binary starts"),
    )
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a port")
        .port()
}

/// Submit the sweep to `base` and wait for it; seconds from submission to the end.
async fn sweep_once(client: &reqwest::Client, base: &str, runs: usize) -> f64 {
    let deadline = Instant::now() + Duration::from_secs(30);
    while client.get(format!("{base}/healthz")).send().await.is_err() {
        assert!(Instant::now() < deadline, "no server");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let speeds: Vec<f64> = (0..runs)
        .map(|i| 40.0 + 40.0 * i as f64 / runs as f64)
        .collect();
    let body = json!({"sweep": {"base": {"builtin": "tight_gap", "gap": 0.6, "dx": 30.0},
                                "vary": {"speed_kmh": speeds}}});
    let started = Instant::now();
    let job: Value = client
        .post(format!("{base}/v1/jobs"))
        .json(&body)
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a job");
    let id = job["id"].as_str().expect("an id").to_owned();
    loop {
        let j: Value = client
            .get(format!("{base}/v1/jobs/{id}"))
            .send()
            .await
            .expect("sent")
            .json()
            .await
            .expect("a job");
        if j["status"] == "succeeded" {
            return started.elapsed().as_secs_f64();
        }
        assert!(j["status"] == "queued" || j["status"] == "running", "{j}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn sweep(pg: &PgServer) {
    let runs = env_usize("TDSTEER_BENCH_SWEEP_RUNS", 2000);
    let rounds = env_usize("TDSTEER_BENCH_ROUNDS", 2);
    let client = reqwest::Client::new();
    let dir = tempfile::tempdir().expect("a directory");
    let (mut a, mut b) = (Vec::new(), Vec::new());
    for round in 0..rounds {
        // A: PostgreSQL, API-only serve and two single-threaded workers.
        {
            let schema = format!("sweep_{round}");
            let port = free_port();
            let base = format!("http://127.0.0.1:{port}");
            let sqlite = format!(
                "sqlite://{}",
                dir.path().join(format!("a{round}.db")).display()
            );
            let _api = spawn(&[
                "serve",
                "--addr",
                &format!("127.0.0.1:{port}"),
                "--database",
                &sqlite,
                "--jobs-database",
                &pg.url(),
                "--database-schema",
                &schema,
                "--workers",
                "0",
                "--max-queued-runs",
                "1000000",
            ]);
            let _w: Vec<Proc> = (0..2)
                .map(|_| {
                    spawn(&[
                        "worker",
                        "--database",
                        &pg.url(),
                        "--database-schema",
                        &schema,
                        "--threads",
                        "1",
                    ])
                })
                .collect();
            let load = uptime();
            let s = sweep_once(&client, &base, runs).await;
            println!(
                "sweep A (PostgreSQL, 2 workers x 1 thread) round {round}: {s:.2} s; load before {}",
                load.trim()
            );
            a.push(s);
        }
        // B: one SQLite process with two worker threads.
        {
            let port = free_port();
            let base = format!("http://127.0.0.1:{port}");
            let sqlite = format!(
                "sqlite://{}",
                dir.path().join(format!("b{round}.db")).display()
            );
            let _api = spawn(&[
                "serve",
                "--addr",
                &format!("127.0.0.1:{port}"),
                "--database",
                &sqlite,
                "--workers",
                "2",
                "--max-queued-runs",
                "1000000",
            ]);
            let load = uptime();
            let s = sweep_once(&client, &base, runs).await;
            println!(
                "sweep B (SQLite, serve --workers 2) round {round}: {s:.2} s; load before {}",
                load.trim()
            );
            b.push(s);
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    println!(
        "sweep: {runs} runs, A mean {:.2} s, B mean {:.2} s, A/B {:.3}",
        mean(&a),
        mean(&b),
        mean(&a) / mean(&b)
    );
}

fn main() {
    let filter: Vec<String> = std::env::args()
        .skip(1)
        .filter(|a| !a.starts_with('-'))
        .collect();
    let wants = |name: &str| filter.is_empty() || filter.iter().any(|f| name.contains(f.as_str()));
    let Some(pg) = PgServer::start() else { return };
    let rt = tokio::runtime::Runtime::new().expect("a runtime");
    if wants("overhead") {
        rt.block_on(overhead(&pg));
    }
    if wants("sweep") {
        rt.block_on(sweep(&pg));
    }
}
