//! Crash safety, the hard way: the real binary serves on a free port over a temporary
//! database, a batch is submitted, the process is SIGKILLed while a run is in flight, and a
//! new process on the same file finishes the job with every run stored exactly once.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use sqlx::sqlite::SqlitePoolOptions;

/// Runs in the batch.
const RUNS: u64 = 40;

struct Server {
    child: Child,
    base: String,
}

impl Server {
    fn start(database: &str) -> Self {
        let port = crate::common::free_port();
        let child = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
            .args([
                "serve",
                "--addr",
                &format!("127.0.0.1:{port}"),
                "--database",
                database,
                "--workers",
                "1",
            ])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("the binary starts");
        Self {
            child,
            base: format!("http://127.0.0.1:{port}"),
        }
    }

    async fn ready(&self, client: &reqwest::Client) {
        let deadline = Instant::now() + Duration::from_secs(30);
        loop {
            if let Ok(r) = client.get(format!("{}/healthz", self.base)).send().await
                && r.status().is_success()
            {
                return;
            }
            assert!(Instant::now() < deadline, "the server did not come up");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// SIGKILL (what `Child::kill` sends on Unix) and reap.
    fn kill(mut self) {
        self.child.kill().expect("SIGKILL delivered");
        self.child.wait().expect("reaped");
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn job(client: &reqwest::Client, server: &Server, id: &str) -> Value {
    client
        .get(format!("{}/v1/jobs/{id}", server.base))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("a job")
}

/// (runs `running`, rows in `run_results`, distinct run indexes there, the job's counter).
async fn stored(database: &str) -> (i64, i64, i64, i64) {
    let pool = SqlitePoolOptions::new()
        .max_connections(1)
        .connect(database)
        .await
        .expect("the database opens");
    let running: i64 = sqlx::query_scalar("SELECT count(*) FROM job_runs WHERE status = 'running'")
        .fetch_one(&pool)
        .await
        .expect("counts");
    let (rows, distinct): (i64, i64) =
        sqlx::query_as("SELECT count(*), count(DISTINCT run_index) FROM run_results")
            .fetch_one(&pool)
            .await
            .expect("counts");
    let completed: i64 = sqlx::query_scalar("SELECT completed FROM jobs")
        .fetch_one(&pool)
        .await
        .expect("one job");
    pool.close().await;
    (running, rows, distinct, completed)
}

#[tokio::test]
async fn a_killed_server_finishes_the_job_on_restart_with_each_run_stored_once() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let database = format!("sqlite://{}", dir.path().join("crash.db").display());
    let client = reqwest::Client::new();

    let mut server = Server::start(&database);
    server.ready(&client).await;
    // Runs of 120 s simulated, six times the 20 s that took 20-30 ms a run after the
    // model's speed-ups, so the kill lands inside one and the job outlasts a restart.
    let speeds: Vec<f64> = (0..RUNS).map(|i| 40.0 + 2.0 * i as f64).collect();
    let body = json!({"sweep": {"base": {"builtin": "tight_gap", "gap": 0.6, "dx": 30.0, "duration": 120.0},
                                "vary": {"speed_kmh": speeds}}});
    let r = client
        .post(format!("{}/v1/jobs", server.base))
        .json(&body)
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), reqwest::StatusCode::ACCEPTED);
    let id = r.json::<Value>().await.expect("a job")["id"]
        .as_str()
        .expect("an id")
        .to_owned();

    // Kill while a run is in flight; if the kill fell between two runs, restart and try
    // again (each cycle is one more crash the job must survive).
    let mut interrupted = 0;
    for _cycle in 0..5 {
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            let j = job(&client, &server, &id).await;
            let done = j["progress"]["completed"].as_u64().expect("progress");
            assert!(done < RUNS, "the job finished before the kill: {j}");
            if done >= 1 {
                break;
            }
            assert!(Instant::now() < deadline, "no progress: {j}");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        server.kill();
        let (running, rows, distinct, completed) = stored(&database).await;
        assert_eq!(rows, distinct, "a run stored twice");
        assert_eq!(rows, completed, "results and the job's counter disagree");
        server = Server::start(&database);
        server.ready(&client).await;
        if running > 0 {
            interrupted += 1;
            break;
        }
    }
    assert_eq!(interrupted, 1, "never killed while a run was in flight");

    let deadline = Instant::now() + Duration::from_secs(120);
    let finished = loop {
        let j = job(&client, &server, &id).await;
        if j["status"] != "queued" && j["status"] != "running" {
            break j;
        }
        assert!(Instant::now() < deadline, "the job did not finish: {j}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(finished["status"], "succeeded", "{finished}");
    assert_eq!(finished["progress"]["completed"], json!(RUNS));
    assert_eq!(finished["progress"]["failed"], json!(0));

    let runs: Value = client
        .get(format!("{}/v1/jobs/{id}/runs?page_size=100", server.base))
        .send()
        .await
        .expect("sent")
        .json()
        .await
        .expect("runs");
    let items = runs["items"].as_array().expect("items");
    assert_eq!(items.len() as u64, RUNS);
    for (i, item) in items.iter().enumerate() {
        assert_eq!(item["index"], json!(i));
        assert_eq!(item["status"], "succeeded");
        assert_eq!(
            item["summary"]["scenario"]["ego"]["speed_kmh"].as_f64(),
            Some(40.0 + 2.0 * i as f64)
        );
    }
    let (running, rows, distinct, completed) = stored(&database).await;
    assert_eq!(running, 0);
    assert_eq!(
        (rows, distinct, completed),
        (RUNS as i64, RUNS as i64, RUNS as i64)
    );
    server.kill();
}
