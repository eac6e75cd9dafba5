//! The shared PostgreSQL job queue with real processes: the queue's claim, lease and
//! heartbeat against a real server, and a claim lost in a crash of the server; three
//! `tdsteer worker` processes on a 300-run job, one SIGKILLed mid-run; two `serve` processes
//! on one database sharing idempotency keys; bad credentials and an unreachable server; the
//! database lost and back while running.
//!
//! Every test starts its own server (tests/it/common/postgres.rs) and is skipped, with one
//! line, where none can be started (unless `TDSTEER_REQUIRE_POSTGRES=1`).

use crate::common;
use crate::common::free_port;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::postgres::PgServer;
use serde_json::{Value, json};
use sqlx::postgres::PgPoolOptions;
use tdsteer::service::jobs::pg_queue::PgJobQueue;
use tdsteer::service::jobs::queue::{JobQueue, NewJob, RunOutput, Submitted};
use tdsteer::service::jobs::{RunWork, Status};
use tdsteer::service::store::postgres;

/// A child process of the real binary, SIGKILLed and reaped when dropped.
pub(crate) struct Proc {
    child: Child,
}

impl Proc {
    pub(crate) fn spawn(args: &[&str]) -> Self {
        let child = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
            .args(args)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the binary starts");
        Self { child }
    }

    fn kill(&mut self) {
        self.child.kill().expect("SIGKILL delivered");
        self.child.wait().expect("reaped");
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `serve --workers N` on a free port, SQLite beside PostgreSQL jobs; its base URL.
fn serve(pg: &PgServer, sqlite: &std::path::Path, workers: usize) -> (Proc, String) {
    let port = free_port();
    let database = format!("sqlite://{}", sqlite.display());
    let proc = Proc::spawn(&[
        "serve",
        "--addr",
        &format!("127.0.0.1:{port}"),
        "--database",
        &database,
        "--jobs-database",
        &pg.url(),
        "--workers",
        &workers.to_string(),
        "--lease",
        "2s",
        "--heartbeat",
        "500ms",
    ]);
    (proc, format!("http://127.0.0.1:{port}"))
}

/// `tdsteer worker --threads 1` with a 2 s lease and 500 ms heartbeat.
fn worker(pg: &PgServer) -> Proc {
    Proc::spawn(&[
        "worker",
        "--database",
        &pg.url(),
        "--threads",
        "1",
        "--lease",
        "2s",
        "--heartbeat",
        "500ms",
    ])
}

pub(crate) async fn ready(client: &reqwest::Client, base: &str) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(r) = client.get(format!("{base}/healthz")).send().await
            && r.status().is_success()
        {
            return;
        }
        assert!(Instant::now() < deadline, "the server did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub(crate) async fn get_json(client: &reqwest::Client, url: String) -> Value {
    client
        .get(url)
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("JSON")
}

fn scenario(speed_kmh: f64, duration: f64) -> Value {
    json!({"builtin": "tight_gap", "gap": 0.6, "dx": 30.0, "speed_kmh": speed_kmh,
           "duration": duration})
}

fn run_work(speed_kmh: f64) -> RunWork {
    serde_json::from_value(json!({
        "kind": "scenario",
        "spec": {"builtin": "step_steer", "speed_kmh": speed_kmh, "duration": 1.0},
    }))
    .expect("a run")
}

fn new_job(runs: usize, key: Option<&str>) -> NewJob {
    NewJob {
        id: uuid::Uuid::now_v7(),
        idempotency_key: key.map(str::to_owned),
        request_hash: [7; 32],
        runs: (0..runs).map(|i| run_work(30.0 + i as f64)).collect(),
        created_at_ms: 0,
    }
}

fn output(text: &str) -> RunOutput {
    RunOutput {
        summary: format!("{{\"by\":\"{text}\"}}"),
        trace_gz: vec![1, 2, 3],
        trace_rows: 1,
    }
}

async fn queue(pg: &PgServer, lease: Duration) -> PgJobQueue {
    let pool = postgres::connect(&pg.url(), postgres::DEFAULT_SCHEMA, 8)
        .await
        .expect("connects and migrates");
    PgJobQueue::new(pool, lease, lease / 4)
}

#[tokio::test]
async fn claims_never_overlap_leases_expire_and_a_late_writer_is_refused() {
    let Some(pg) = PgServer::start() else { return };
    // Long enough that 40 claims and 39 durable completions (each waiting for its fsync)
    // end well within it on a loaded machine.
    let lease = Duration::from_secs(6);
    let q = queue(&pg, lease).await;
    let Submitted::Created(job) = q.submit(new_job(40, None), 1000).await.expect("submits") else {
        panic!("not created");
    };
    assert_eq!(job.total, 40);

    // Eight claimers at once: SKIP LOCKED hands each run to exactly one.
    let claims = futures::future::join_all((0..8).map(|_| {
        let q = q.clone();
        async move {
            let mut mine = Vec::new();
            while let Some(c) = q.claim_next().await.expect("claims") {
                mine.push(c);
                if mine.len() == 10 {
                    break;
                }
            }
            mine
        }
    }))
    .await;
    let mut indexes: Vec<u32> = claims.iter().flatten().map(|c| c.index).collect();
    indexes.sort_unstable();
    assert_eq!(
        indexes,
        (0..40).collect::<Vec<_>>(),
        "each run claimed once"
    );
    assert!(
        q.claim_next().await.expect("claims").is_none(),
        "all leases hold"
    );

    // Complete all but run 0 in time; run 0's lease expires.
    let mut first = None;
    for c in claims.into_iter().flatten() {
        if c.index == 0 {
            first = Some(c);
        } else {
            assert!(q.complete_run(&c, output("a")).await.expect("stores"));
        }
    }
    let first = first.expect("run 0 claimed");
    assert!(
        q.heartbeat(&first).await.expect("renews"),
        "the lease renews"
    );
    tokio::time::sleep(lease + Duration::from_millis(300)).await;
    let again = q
        .claim_next()
        .await
        .expect("claims")
        .expect("the expired run");
    assert_eq!(again.index, 0);
    assert!(again.attempt > first.attempt, "a new lease token");
    let claims: i64 = sqlx::query_scalar(
        "SELECT claims FROM tdsteer.job_runs r JOIN tdsteer.jobs j ON j.seq = r.job_seq \
         WHERE j.id = $1 AND r.run_index = 0",
    )
    .bind(job.id.to_string())
    .fetch_one(q.pool())
    .await
    .expect("reads");
    assert_eq!(claims, 2);
    // The first holder is late: refused, nothing stored; its heartbeat says stop.
    assert!(
        !q.complete_run(&first, output("late"))
            .await
            .expect("answers")
    );
    assert!(!q.heartbeat(&first).await.expect("answers"));
    assert!(q.complete_run(&again, output("b")).await.expect("stores"));
    // A replay of the stored completion stores nothing more.
    assert!(!q.complete_run(&again, output("c")).await.expect("answers"));

    let done = q.get(job.id).await.expect("reads").expect("the job");
    assert_eq!(
        (done.status, done.completed, done.failed),
        (Status::Succeeded, 40, 0)
    );
    assert!(done.finished_at_ms.is_some());
    let (rows, distinct): (i64, i64) =
        sqlx::query_as("SELECT count(*), count(DISTINCT run_index) FROM tdsteer.run_results")
            .fetch_one(q.pool())
            .await
            .expect("counts");
    assert_eq!((rows, distinct), (40, 40));
    let trace = q.trace(job.id, 0).await.expect("reads").expect("a trace");
    assert_eq!(trace.summary, "{\"by\":\"b\"}");
}

/// Counts of job `id` as stored: (status, completed, started_at set, finished_at set).
async fn counts(q: &PgJobQueue, id: uuid::Uuid) -> (Status, u64, bool, bool) {
    let j = q.get(id).await.expect("reads").expect("the job");
    (
        j.status,
        j.completed,
        j.started_at_ms.is_some(),
        j.finished_at_ms.is_some(),
    )
}

#[tokio::test]
async fn a_completion_claims_the_next_run_in_its_statement() {
    let Some(pg) = PgServer::start() else { return };
    let lease = Duration::from_secs(6);
    let q = queue(&pg, lease).await;
    let Submitted::Created(a) = q.submit(new_job(3, None), 1000).await.expect("submits") else {
        panic!("not created");
    };
    let Submitted::Created(b) = q.submit(new_job(1, None), 1000).await.expect("submits") else {
        panic!("not created");
    };
    let first = q.claim_next().await.expect("claims").expect("run 0");
    assert_eq!((first.job_id, first.index), (a.id, 0));

    // The next run of the same job: its job counted once, not started again.
    let (held, next) = q
        .complete_and_claim(&first, output("0"))
        .await
        .expect("stores");
    assert!(held);
    let next = next.expect("run 1 claimed with the completion");
    assert_eq!((next.job_id, next.index), (a.id, 1));
    assert!(next.attempt > first.attempt, "a token of its own");
    assert_eq!(counts(&q, a.id).await, (Status::Running, 1, true, false));
    assert!(
        q.heartbeat(&next).await.expect("renews"),
        "the folded claim holds a lease"
    );

    // A claim whose lease expired: the completion is refused, and the fold takes the run
    // again with a new token, as any claimer would.
    tokio::time::sleep(lease + Duration::from_millis(300)).await;
    let (held, again) = q
        .complete_and_claim(&next, output("late"))
        .await
        .expect("answers");
    assert!(!held, "a late writer stores nothing");
    let again = again.expect("the expired run claimed again");
    assert_eq!((again.job_id, again.index), (a.id, 1));
    assert!(again.attempt > next.attempt);
    assert_eq!(counts(&q, a.id).await, (Status::Running, 1, true, false));

    let (held, last) = q
        .complete_and_claim(&again, output("1"))
        .await
        .expect("stores");
    assert!(held);
    let last = last.expect("run 2");
    assert_eq!((last.job_id, last.index), (a.id, 2));

    // The last run of job a: a is finished, and the fold's claim starts job b.
    assert_eq!(counts(&q, b.id).await, (Status::Queued, 0, false, false));
    let (held, other) = q
        .complete_and_claim(&last, output("2"))
        .await
        .expect("stores");
    assert!(held);
    let other = other.expect("job b's run");
    assert_eq!((other.job_id, other.index), (b.id, 0));
    assert_eq!(counts(&q, a.id).await, (Status::Succeeded, 3, true, true));
    assert_eq!(counts(&q, b.id).await, (Status::Running, 0, true, false));

    // Nothing left to claim.
    let (held, none) = q
        .complete_and_claim(&other, output("b"))
        .await
        .expect("stores");
    assert!(held);
    assert!(none.is_none());
    assert_eq!(counts(&q, b.id).await, (Status::Succeeded, 1, true, true));
    let trace = q.trace(a.id, 1).await.expect("reads").expect("a trace");
    assert_eq!(
        trace.summary, "{\"by\":\"1\"}",
        "the late writer's result is not stored"
    );
    let rows: i64 = sqlx::query_scalar("SELECT count(*) FROM tdsteer.run_results")
        .fetch_one(q.pool())
        .await
        .expect("counts");
    assert_eq!(rows, 4, "one result per run");
}

#[tokio::test]
async fn a_cancel_reaches_a_run_in_flight_at_its_next_heartbeat() {
    let Some(pg) = PgServer::start() else { return };
    let q = queue(&pg, Duration::from_secs(10)).await;
    let Submitted::Created(job) = q.submit(new_job(3, None), 1000).await.expect("submits") else {
        panic!("not created");
    };
    let held = q.claim_next().await.expect("claims").expect("run 0");
    let cancelled = q.cancel(job.id).await.expect("cancels").expect("the job");
    assert_eq!(cancelled.status, Status::Cancelled);
    assert_eq!(cancelled.cancelled, 2);
    assert!(
        cancelled.finished_at_ms.is_none(),
        "run 0 is still in flight"
    );
    // The worker's heartbeat learns of it, and the run ends cancelled with its job.
    assert!(!q.heartbeat(&held).await.expect("answers"));
    let after = q.get(job.id).await.expect("reads").expect("the job");
    assert_eq!((after.cancelled, after.completed), (3, 0));
    assert!(after.finished_at_ms.is_some());
    assert!(!q.complete_run(&held, output("x")).await.expect("answers"));
    assert_eq!(
        q.run_status(job.id, 0).await.expect("reads"),
        Some(Status::Cancelled)
    );
}

/// A claim commits without waiting for the disk, so a crash of the server can lose it after
/// its worker started the run. The next claim of that run after the restart must hand out a
/// new lease token (with `attempt + 1` it handed out the lost claim's again): the lost
/// claim's holder is then refused at its heartbeat and its completion, as a late writer.
#[tokio::test]
async fn a_claim_lost_in_a_server_crash_never_hands_its_token_out_again() {
    let Some(pg) = PgServer::start() else { return };
    {
        let q = queue(&pg, Duration::from_secs(30)).await;
        // The WAL writer flushes asynchronous commits every `wal_writer_delay`: at 10 s, a
        // claim's commit is still in the server's WAL buffers when it is killed below.
        sqlx::raw_sql("ALTER SYSTEM SET wal_writer_delay = '10s'")
            .execute(q.pool())
            .await
            .expect("sets");
        sqlx::raw_sql("SELECT pg_reload_conf()")
            .execute(q.pool())
            .await
            .expect("reloads");
    }
    // Should a tick of the WAL writer fall between the claim and the kill, the claim
    // survives: the round is tried again with a new job.
    for _round in 0..5 {
        let (job, lost) = {
            let q = queue(&pg, Duration::from_secs(30)).await;
            let Submitted::Created(job) = q.submit(new_job(1, None), 1000).await.expect("submits")
            else {
                panic!("not created");
            };
            let lost = q.claim_next().await.expect("claims").expect("run 0");
            assert_eq!(
                q.run_status(job.id, 0).await.expect("reads"),
                Some(Status::Running),
                "the claim is committed and seen"
            );
            (job, lost)
        };
        // Killed: no process of the server writes anything on its way out.
        pg.stop();
        pg.start_again().expect("restarts");
        let q = queue(&pg, Duration::from_secs(30)).await;
        match q.run_status(job.id, 0).await.expect("reads") {
            Some(Status::Queued) => {}
            Some(Status::Running) => continue,
            other => panic!("run 0 after the restart: {other:?}"),
        }
        // The lost claim's worker still runs it; another worker claims it again.
        let again = q
            .claim_next()
            .await
            .expect("claims")
            .expect("the run again");
        assert_eq!((again.job_id, again.index), (job.id, 0));
        assert!(
            again.attempt > lost.attempt,
            "token {} handed out after the token {} lost in the crash",
            again.attempt,
            lost.attempt
        );
        assert!(
            !q.heartbeat(&lost).await.expect("answers"),
            "the lost claim's holder is told to drop the run"
        );
        assert!(
            !q.complete_run(&lost, output("lost"))
                .await
                .expect("answers")
        );
        assert!(q.heartbeat(&again).await.expect("renews"));
        assert!(
            q.complete_run(&again, output("again"))
                .await
                .expect("stores")
        );
        let trace = q.trace(job.id, 0).await.expect("reads").expect("a trace");
        assert_eq!(trace.summary, "{\"by\":\"again\"}");
        let done = q.get(job.id).await.expect("reads").expect("the job");
        assert_eq!((done.status, done.completed), (Status::Succeeded, 1));
        return;
    }
    panic!(
        "in 5 rounds the claim reached the disk before the kill; server log:\n{}",
        pg.log()
    );
}

/// The schema is configurable: two schemas on one server hold two independent queues.
#[tokio::test]
async fn each_schema_is_its_own_store() {
    let Some(pg) = PgServer::start() else { return };
    let a = postgres::connect(&pg.url(), "tenant_a", 2)
        .await
        .expect("a");
    let b = postgres::connect(&pg.url(), "tenant_b", 2)
        .await
        .expect("b");
    let qa = PgJobQueue::new(a, Duration::from_secs(5), Duration::from_secs(1));
    let qb = PgJobQueue::new(b, Duration::from_secs(5), Duration::from_secs(1));
    qa.submit(new_job(2, Some("k")), 100)
        .await
        .expect("submits");
    assert_eq!(qa.queued_runs().await.expect("counts"), 2);
    assert_eq!(qb.queued_runs().await.expect("counts"), 0);
    // The same key in the other schema is a new job.
    let created = qb
        .submit(new_job(1, Some("k")), 100)
        .await
        .expect("submits");
    assert!(matches!(created, Submitted::Created(_)), "{created:?}");
    let commit: String = sqlx::query_scalar("SHOW synchronous_commit")
        .fetch_one(qa.pool())
        .await
        .expect("shows");
    assert_eq!(commit, "on");
}

/// Runs in the crash test's job.
const CRASH_RUNS: usize = 300;

#[tokio::test]
async fn three_workers_one_killed_mid_run_the_job_completes_with_every_run_stored_once() {
    let Some(pg) = PgServer::start() else { return };
    let dir = tempfile::tempdir().expect("a temporary directory");
    let client = reqwest::Client::new();
    // The API only: every run is done by the worker processes.
    let (_api, base) = serve(&pg, &dir.path().join("api.db"), 0);
    ready(&client, &base).await;
    let mut workers: Vec<Proc> = (0..3).map(|_| worker(&pg)).collect();

    let speeds: Vec<f64> = (0..CRASH_RUNS).map(|i| 40.0 + 0.1 * i as f64).collect();
    // 120 s of simulated time: runs long next to the worker's three round trips, so a kill
    // lands inside one, and a job long enough for several kill cycles if one does not (at
    // 8 s, 300 runs took 3 s and a kill fell between runs; after the model's speed-ups 20 s
    // took 3 s again, and a kill that fell between runs left no second cycle in CI; 60 s
    // took 7 s on a quiet machine).
    let body = json!({"sweep": {"base": scenario(40.0, 120.0), "vary": {"speed_kmh": speeds}}});
    let r = client
        .post(format!("{base}/v1/jobs"))
        .json(&body)
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), reqwest::StatusCode::ACCEPTED);
    let id = r.json::<Value>().await.expect("a job")["id"]
        .as_str()
        .expect("an id")
        .to_owned();

    let pool = PgPoolOptions::new()
        .max_connections(1)
        .connect(&pg.url())
        .await
        .expect("connects");
    let retaken = || async {
        sqlx::query_scalar::<_, i64>("SELECT count(*) FROM tdsteer.job_runs WHERE claims > 1")
            .fetch_one(&pool)
            .await
            .expect("counts")
    };
    // Kill a worker once a tenth of the runs are done. Busy without pause, it is almost
    // always inside a run; if the kill fell between two runs (no run is taken over once
    // the lease has passed), start a new worker and kill another, up to five times.
    let deadline = Instant::now() + Duration::from_secs(180);
    let mut kills = 0;
    for cycle in 0..5 {
        loop {
            let j = get_json(&client, format!("{base}/v1/jobs/{id}")).await;
            let done = j["progress"]["completed"].as_u64().expect("progress") as usize;
            assert!(done < CRASH_RUNS, "finished before the kill: {j}");
            if done >= (cycle + 1) * CRASH_RUNS / 10 {
                break;
            }
            assert!(Instant::now() < deadline, "no progress: {j}");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        workers[0].kill();
        kills += 1;
        workers[0] = worker(&pg);
        // Past the 2 s lease, the killed worker's run has been claimed again.
        tokio::time::sleep(Duration::from_millis(3000)).await;
        if retaken().await >= 1 {
            break;
        }
    }
    assert!(
        retaken().await >= 1,
        "no run was taken over from a killed worker"
    );

    // Progress written by other processes is what the API reports, to the end.
    let deadline = Instant::now() + Duration::from_secs(240);
    let finished = loop {
        let j = get_json(&client, format!("{base}/v1/jobs/{id}")).await;
        if j["status"] != "queued" && j["status"] != "running" {
            break j;
        }
        assert!(Instant::now() < deadline, "the job did not finish: {j}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    // For the log of a failure: how near the kills came to the job's end.
    eprintln!(
        "{kills} kill(s); the job ran from {} to {}",
        finished["started_at"], finished["finished_at"]
    );
    assert_eq!(finished["status"], "succeeded", "{finished}");
    assert_eq!(finished["progress"]["completed"], json!(CRASH_RUNS));

    let (rows, distinct): (i64, i64) =
        sqlx::query_as("SELECT count(*), count(DISTINCT run_index) FROM tdsteer.run_results")
            .fetch_one(&pool)
            .await
            .expect("counts");
    assert_eq!((rows, distinct), (CRASH_RUNS as i64, CRASH_RUNS as i64));
    let runs = get_json(&client, format!("{base}/v1/jobs/{id}/runs?page_size=500")).await;
    let items = runs["items"].as_array().expect("items");
    assert_eq!(items.len(), CRASH_RUNS);
    for (i, item) in items.iter().enumerate() {
        assert_eq!(item["status"], "succeeded");
        let speed = item["summary"]["scenario"]["ego"]["speed_kmh"]
            .as_f64()
            .expect("a speed");
        assert!(
            (speed - (40.0 + 0.1 * i as f64)).abs() < 1e-9,
            "run {i}: {speed}"
        );
    }
}

#[tokio::test]
async fn two_serve_processes_share_one_queue_and_its_idempotency_keys() {
    let Some(pg) = PgServer::start() else { return };
    let dir = tempfile::tempdir().expect("a temporary directory");
    let client = reqwest::Client::new();
    let (_a, a) = serve(&pg, &dir.path().join("a.db"), 1);
    let (_b, b) = serve(&pg, &dir.path().join("b.db"), 0);
    ready(&client, &a).await;
    ready(&client, &b).await;
    let body = json!({"scenarios": [scenario(40.0, 2.0), scenario(50.0, 2.0)]});
    let post = |base: &str, body: &Value| {
        client
            .post(format!("{base}/v1/jobs"))
            .header("idempotency-key", "sweep-42")
            .json(body)
            .send()
    };
    // The same key through each process, concurrently: one job.
    let (ra, rb) = tokio::join!(post(&a, &body), post(&b, &body));
    let (ra, rb) = (ra.expect("sent"), rb.expect("sent"));
    // A replay is answered as the first submission was (202, the same job).
    assert_eq!(ra.status(), reqwest::StatusCode::ACCEPTED);
    assert_eq!(rb.status(), reqwest::StatusCode::ACCEPTED);
    let ja: Value = ra.json().await.expect("a job");
    let jb: Value = rb.json().await.expect("a job");
    assert_eq!(ja["id"], jb["id"], "one job: {ja} {jb}");
    // The key with another body, through either process: 422.
    let other = json!({"scenarios": [scenario(60.0, 2.0)]});
    for base in [&a, &b] {
        let r = post(base, &other).await.expect("sent");
        assert_eq!(r.status(), reqwest::StatusCode::UNPROCESSABLE_ENTITY);
    }
    // A runs it; B sees it finish.
    let id = ja["id"].as_str().expect("an id");
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let j = get_json(&client, format!("{b}/v1/jobs/{id}")).await;
        if j["status"] == "succeeded" {
            break;
        }
        assert!(Instant::now() < deadline, "not finished: {j}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let listed = get_json(&client, format!("{a}/v1/jobs")).await;
    assert_eq!(listed["items"].as_array().expect("items").len(), 1);
}

/// Run the binary to its exit; (status, stderr, elapsed).
fn run_to_exit(args: &[&str]) -> (std::process::ExitStatus, String, Duration) {
    let started = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(args)
        .env("RUST_LOG", "off")
        .stdin(Stdio::null())
        .output()
        .expect("the binary runs");
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
        started.elapsed(),
    )
}

#[tokio::test]
async fn a_wrong_password_or_no_server_exits_non_zero_within_10_s_with_one_line() {
    let Some(pg) = PgServer::start() else { return };
    let dir = tempfile::tempdir().expect("a temporary directory");
    let wrong = pg
        .url()
        .replace(common::postgres::PASSWORD, "not-the-password");
    let nobody = format!("postgres://tdsteer:x@127.0.0.1:{}/postgres", free_port());
    let sqlite = format!("sqlite://{}", dir.path().join("x.db").display());
    let port = free_port().to_string();
    let addr = format!("127.0.0.1:{port}");
    for url in [&wrong, &nobody] {
        for args in [
            vec!["worker", "--database", url.as_str()],
            vec![
                "serve",
                "--addr",
                &addr,
                "--database",
                &sqlite,
                "--jobs-database",
                url.as_str(),
            ],
        ] {
            let (status, stderr, elapsed) = run_to_exit(&args);
            assert!(!status.success(), "{args:?} succeeded");
            assert!(
                elapsed < Duration::from_secs(10),
                "{args:?} took {elapsed:?}"
            );
            let lines: Vec<&str> = stderr.lines().collect();
            assert_eq!(lines.len(), 1, "{args:?}: {stderr}");
            assert!(
                lines[0].contains("cannot connect to PostgreSQL"),
                "{stderr}"
            );
            assert!(
                !lines[0].contains("not-the-password"),
                "the password shows: {stderr}"
            );
        }
    }
    let (status, stderr, _) = run_to_exit(&["worker", "--database", &sqlite]);
    assert!(!status.success());
    assert!(
        stderr.contains("needs a PostgreSQL job database"),
        "{stderr}"
    );
}

#[tokio::test]
async fn the_database_lost_is_503_with_retry_after_and_the_workers_resume() {
    let Some(pg) = PgServer::start() else { return };
    let dir = tempfile::tempdir().expect("a temporary directory");
    let client = reqwest::Client::new();
    let (_api, base) = serve(&pg, &dir.path().join("api.db"), 0);
    ready(&client, &base).await;
    let _worker = worker(&pg);
    let speeds: Vec<f64> = (0..100).map(|i| 40.0 + 0.2 * i as f64).collect();
    let body = json!({"sweep": {"base": scenario(40.0, 20.0), "vary": {"speed_kmh": speeds}}});
    let r = client
        .post(format!("{base}/v1/jobs"))
        .json(&body)
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), reqwest::StatusCode::ACCEPTED);
    let id = r.json::<Value>().await.expect("a job")["id"]
        .as_str()
        .expect("an id")
        .to_owned();

    // The worker is up (it has stored a run) before the database goes: a worker that cannot
    // reach it at start exits by design (tested above).
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let j = get_json(&client, format!("{base}/v1/jobs/{id}")).await;
        if j["progress"]["completed"].as_u64().expect("progress") >= 1 {
            assert_ne!(j["status"], "succeeded", "finished before the loss: {j}");
            break;
        }
        assert!(Instant::now() < deadline, "no progress: {j}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    pg.stop();
    let r = client
        .get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), reqwest::StatusCode::SERVICE_UNAVAILABLE);
    assert_eq!(
        r.headers()
            .get("content-type")
            .and_then(|v| v.to_str().ok()),
        Some("application/problem+json")
    );
    let retry: u64 = r
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse().ok())
        .expect("a Retry-After in seconds");
    assert!(retry >= 1);
    let problem: Value = r.json().await.expect("a problem");
    assert_eq!(problem["status"], 503);

    // Down for a few seconds (the worker backs off), then back on the same port.
    tokio::time::sleep(Duration::from_secs(3)).await;
    pg.start_again().expect("the server restarts");
    let deadline = Instant::now() + Duration::from_secs(120);
    let finished = loop {
        if let Ok(r) = client.get(format!("{base}/v1/jobs/{id}")).send().await
            && r.status().is_success()
        {
            let j: Value = r.json().await.expect("a job");
            if j["status"] != "queued" && j["status"] != "running" {
                break j;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the job did not finish\n{}",
            pg.log()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert_eq!(finished["status"], "succeeded", "{finished}");
    assert_eq!(finished["progress"]["completed"], json!(100));
}

/// Two heartbeats dropping a cancelled job's last two runs at once, or a completion beside
/// a drop: each statement reads the other run as still in flight, and before
/// `CLOSE_IF_IDLE` neither finished the job, whose `finished_at` then stayed unset (and
/// retention never pruned it). Forty rounds of each pairing, run concurrently.
#[tokio::test]
async fn a_cancelled_job_is_finished_whichever_of_its_last_runs_ends_last() {
    let Some(pg) = PgServer::start() else { return };
    let q = queue(&pg, Duration::from_secs(30)).await;
    for round in 0..80 {
        let Submitted::Created(job) = q.submit(new_job(3, None), 10_000).await.expect("submits")
        else {
            panic!("not created");
        };
        let a = q.claim_next().await.expect("claims").expect("run 0");
        let b = q.claim_next().await.expect("claims").expect("run 1");
        let cancelled = q.cancel(job.id).await.expect("cancels").expect("the job");
        assert_eq!(cancelled.status, Status::Cancelled);
        assert!(cancelled.finished_at_ms.is_none(), "two runs in flight");
        if round % 2 == 0 {
            let (ra, rb) = tokio::join!(q.heartbeat(&a), q.heartbeat(&b));
            assert!(
                !ra.expect("answers") && !rb.expect("answers"),
                "both dropped"
            );
        } else {
            let (ra, rb) = tokio::join!(q.complete_run(&a, output("a")), q.heartbeat(&b));
            assert!(
                ra.expect("answers"),
                "a completion after a cancel still counts"
            );
            assert!(!rb.expect("answers"), "the other run is dropped");
        }
        let after = q.get(job.id).await.expect("reads").expect("the job");
        assert_eq!(after.status, Status::Cancelled);
        assert!(
            after.finished_at_ms.is_some(),
            "round {round}: no run in flight, yet the job is not finished"
        );
    }
}

/// Claims, cancels and deletes of the same jobs at once: they lock runs before their job
/// alike, so none of them deadlocks another (PostgreSQL would abort one with an error after
/// `deadlock_timeout`). The window is narrow: on the code with the old lock order these
/// 40 rounds passed too, so this checks that concurrent claims, cancels and deletes answer
/// without an error; the order itself is argued in pg_queue.rs's module doc.
#[tokio::test]
async fn claims_cancels_and_deletes_at_once_never_deadlock() {
    let Some(pg) = PgServer::start() else { return };
    let q = queue(&pg, Duration::from_secs(30)).await;
    for round in 0..40 {
        let Submitted::Created(job) = q.submit(new_job(4, None), 10_000).await.expect("submits")
        else {
            panic!("not created");
        };
        let (c1, c2, cancel) = tokio::join!(q.claim_next(), q.claim_next(), async {
            if round % 2 == 0 {
                q.cancel(job.id).await.map(|_| ())
            } else {
                q.delete(job.id).await.map(|_| ())
            }
        });
        c1.unwrap_or_else(|e| panic!("round {round}: a claim failed: {e}"));
        c2.unwrap_or_else(|e| panic!("round {round}: a claim failed: {e}"));
        cancel.unwrap_or_else(|e| panic!("round {round}: the cancel or delete failed: {e}"));
        // Whatever was claimed ends (dropped, refused or completed) without an error.
        while let Some(run) = q.claim_next().await.expect("claims") {
            q.complete_run(&run, output("drain"))
                .await
                .expect("answers");
        }
    }
}
