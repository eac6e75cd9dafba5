//! `TestApp`: the real router over a real SQLite file in a temporary directory (or a real
//! PostgreSQL server started for the test, [`TestAppBuilder::postgres`]), on an ephemeral
//! port, with a reqwest client.

#![allow(dead_code)]

pub mod postgres;
pub mod snapshot;

pub use snapshot::four_obstacles_two_edges;

use std::net::SocketAddr;
use std::time::Duration;

use serde_json::{Value, json};
use tdsteer::service::config::{Config, Retention};
use tdsteer::service::{AppState, router};

/// A running service for one test.
pub struct TestApp {
    /// Where it listens.
    pub addr: SocketAddr,
    /// A client for it.
    pub client: reqwest::Client,
    /// Its state (store access for assertions).
    pub state: AppState,
    /// Keeps the database directory alive.
    _dir: tempfile::TempDir,
    /// The PostgreSQL server, when the app stores there (stopped on drop).
    pub postgres: Option<postgres::PgServer>,
}

/// Builder of a [`TestApp`].
#[derive(Default)]
pub struct TestAppBuilder {
    retention: Option<Retention>,
    max_body_bytes: Option<usize>,
    edits: Vec<ConfigEdit>,
    postgres: bool,
}

/// A change to the configuration before the service starts.
type ConfigEdit = Box<dyn FnOnce(&mut Config) + Send>;

impl TestAppBuilder {
    /// Prune by this retention, every 50 ms.
    pub fn retention(mut self, retention: Retention) -> Self {
        self.retention = Some(retention);
        self
    }

    /// Set the body limit.
    pub fn max_body_bytes(mut self, n: usize) -> Self {
        self.max_body_bytes = Some(n);
        self
    }

    /// Change the configuration further (keys, hosts, timeouts).
    pub fn configure(mut self, edit: impl FnOnce(&mut Config) + Send + 'static) -> Self {
        self.edits.push(Box::new(edit));
        self
    }

    /// Store in a real PostgreSQL server started for this app (`--database postgres://…`)
    /// when `on`, else in the SQLite file.
    pub fn postgres(mut self, on: bool) -> Self {
        self.postgres = on;
        self
    }

    /// Start the service; `None` when it was to store in PostgreSQL and no server can be
    /// started here (the harness printed one line; `TDSTEER_REQUIRE_POSTGRES=1` panics
    /// instead).
    pub async fn try_spawn(self) -> Option<TestApp> {
        let dir = tempfile::tempdir().expect("a temporary directory");
        let (url, server) = if self.postgres {
            let server = postgres::PgServer::start()?;
            (server.url(), Some(server))
        } else {
            let url = format!("sqlite://{}", dir.path().join("tdsteer.db").display());
            (url, None)
        };
        let mut config = Config::with_database(url);
        config.retain_evaluations = self.retention;
        config.retention_interval = Duration::from_millis(50);
        if let Some(n) = self.max_body_bytes {
            config.max_body_bytes = n;
        }
        for edit in self.edits {
            edit(&mut config);
        }
        let state = AppState::start(config).await.expect("the service starts");
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("an ephemeral port");
        let addr = listener.local_addr().expect("a bound address");
        serve(listener, state.clone());
        Some(TestApp {
            addr,
            client: reqwest::Client::new(),
            state,
            _dir: dir,
            postgres: server,
        })
    }

    /// Start the service (on SQLite unless [`TestAppBuilder::postgres`] said otherwise and a
    /// server exists).
    pub async fn spawn(self) -> TestApp {
        let postgres = self.postgres;
        match self.try_spawn().await {
            Some(app) => app,
            None => panic!("no PostgreSQL server for an app that needs one ({postgres})"),
        }
    }
}

impl TestApp {
    /// Start with the defaults.
    pub async fn spawn() -> Self {
        TestAppBuilder::default().spawn().await
    }

    /// A builder for non-default configurations.
    pub fn builder() -> TestAppBuilder {
        TestAppBuilder::default()
    }

    /// `http://addr{path}`.
    pub fn url(&self, path: &str) -> String {
        format!("http://{}{path}", self.addr)
    }

    /// POST a JSON value to the evaluate endpoint.
    pub async fn evaluate(&self, body: &Value) -> reqwest::Response {
        self.client
            .post(self.url("/v1/snapshots/evaluate"))
            .json(body)
            .send()
            .await
            .expect("the request is sent")
    }

    /// POST raw bytes with a content type to the evaluate endpoint.
    pub async fn evaluate_raw(
        &self,
        body: impl Into<reqwest::Body>,
        content_type: &str,
    ) -> reqwest::Response {
        self.client
            .post(self.url("/v1/snapshots/evaluate"))
            .header("content-type", content_type)
            .body(body)
            .send()
            .await
            .expect("the request is sent")
    }

    /// GET a path with one header set.
    pub async fn get_with(&self, path: &str, name: &str, value: &str) -> reqwest::Response {
        self.client
            .get(self.url(path))
            .header(name, value)
            .send()
            .await
            .expect("sent")
    }

    /// `method path` with the API key `key` as its bearer token and, when given, a JSON
    /// body.
    pub async fn send_as(
        &self,
        method: reqwest::Method,
        path: &str,
        key: &str,
        body: Option<&Value>,
    ) -> reqwest::Response {
        let mut request = self.client.request(method, self.url(path)).bearer_auth(key);
        if let Some(body) = body {
            request = request.json(body);
        }
        request.send().await.expect("sent")
    }

    /// GET a path.
    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client
            .get(self.url(path))
            .send()
            .await
            .expect("the request is sent")
    }
}

/// Serve `state` on `listener` with the service's own server (its timeouts and
/// connection cap from the state's configuration) until the test ends.
pub fn serve(listener: tokio::net::TcpListener, state: AppState) {
    let limits = tdsteer::service::server::Limits::from_config(&state.config);
    let stats = state.server.clone();
    let app = router(state);
    tokio::spawn(tdsteer::service::server::serve(
        listener,
        app,
        limits,
        stats,
        std::future::pending(),
    ));
}

/// A port free on 127.0.0.1 a moment ago, for a child process (a tdsteer or a PostgreSQL
/// server) to listen on.
///
/// Taken from 20000-32767, below Linux's ephemeral range (32768-60999): a port the kernel
/// handed out for `bind(0)` or for the local end of an outgoing connection (every test's
/// HTTP client makes those) would be given out again by the kernel as soon as it was
/// released, so between this check and the child's own bind another socket could take it.
/// No kernel-chosen socket takes a port below that range, and each call of this process
/// moves on to the next one, so two tests never receive the same port.
pub fn free_port() -> u16 {
    use std::sync::atomic::{AtomicU32, Ordering};
    const FIRST: u32 = 20_000;
    const SPAN: u32 = 32_768 - FIRST;
    static NEXT: AtomicU32 = AtomicU32::new(u32::MAX);
    // Start at a place that depends on the process, so that two test binaries run at
    // once (or a tdsteer left over from an earlier run) are unlikely to meet.
    let _ = NEXT.compare_exchange(
        u32::MAX,
        std::process::id().wrapping_mul(7_919) % SPAN,
        Ordering::SeqCst,
        Ordering::SeqCst,
    );
    for _ in 0..SPAN {
        let port = (FIRST + NEXT.fetch_add(1, Ordering::SeqCst) % SPAN) as u16;
        if std::net::TcpListener::bind(("127.0.0.1", port)).is_ok() {
            return port;
        }
    }
    panic!("no free port below the ephemeral range");
}

/// `tdsteer serve` (the real binary) on 127.0.0.1:`port` over the SQLite file `database`,
/// without the environment's API keys, its standard output discarded; the caller adds
/// its own flags, environment and standard error.
pub fn serve_command(port: u16, database: &std::path::Path) -> std::process::Command {
    let mut command = std::process::Command::new(env!("CARGO_BIN_EXE_tdsteer"));
    command
        .args(["serve", "--addr", &format!("127.0.0.1:{port}")])
        .arg("--database")
        .arg(format!("sqlite://{}", database.display()))
        .env_remove("TDSTEER_API_KEYS")
        .stdout(std::process::Stdio::null());
    command
}

/// Wait (up to 20 s) until the service at `base` answers `/readyz` with 200.
pub async fn wait_ready(client: &reqwest::Client, base: &str) {
    let deadline = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(r) = client.get(format!("{base}/readyz")).send().await
            && r.status() == reqwest::StatusCode::OK
        {
            return;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "the service did not start"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A minimal valid snapshot: the ego at the origin at 20 m/s and nothing else.
pub fn empty_snapshot() -> Value {
    json!({
        "ego": {
            "position": {"x": 0.0, "y": 0.0},
            "yaw": 0.0,
            "velocity": {"x": 20.0, "y": 0.0}
        }
    })
}

/// Post `body` to `POST /v1/snapshots/assess`.
pub async fn assess(app: &TestApp, body: &Value) -> reqwest::Response {
    app.client
        .post(app.url("/v1/snapshots/assess"))
        .json(body)
        .send()
        .await
        .expect("sent")
}

/// Post `body` to `POST /v1/snapshots/assess` and return the 200's JSON.
pub async fn assess_ok(app: &TestApp, body: &Value) -> Value {
    let response = assess(app, body).await;
    assert_eq!(response.status(), reqwest::StatusCode::OK);
    response.json().await.expect("JSON")
}

/// The two tight-gap assessments `ideal` and `human` (posted in that order, session
/// `tight-gap`, from [`tdsteer::service::examples::tight_gap_assessment`]) read back: the
/// human's by id with its request as posted, the session's in time order a page at a
/// time, the human's plot (drawn again from the stored model input), and a 404 for an id
/// not stored.
pub async fn assessments_read_back(app: &TestApp, ideal: &Value, human: &Value) {
    use reqwest::StatusCode;
    use tdsteer::service::examples::tight_gap_assessment;
    let id = human["id"].as_str().expect("stored");
    let stored: Value = app
        .get(&format!("/v1/assessments/{id}"))
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(&stored["response"], human);
    assert_eq!(stored["request"], tight_gap_assessment("table4_driver_1"));
    let page: Value = app
        .get("/v1/sessions/tight-gap/assessments?page_size=1")
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(&page["assessments"][0]["response"], ideal);
    let token = page["next_page_token"].as_str().expect("a second page");
    let page: Value = app
        .get(&format!(
            "/v1/sessions/tight-gap/assessments?page_size=1&page_token={token}"
        ))
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(&page["assessments"][0]["response"], human);
    assert_eq!(page["next_page_token"], Value::Null);
    let plot = app.get(&format!("/v1/assessments/{id}/plot.svg")).await;
    assert_eq!(plot.status(), StatusCode::OK);
    assert_eq!(content_type(&plot), "image/svg+xml");
    let svg = plot.text().await.expect("text");
    assert!(
        svg.starts_with("<svg") && svg.contains("ideal driver"),
        "{}",
        &svg[..svg.len().min(200)]
    );
    let missing = app
        .get("/v1/assessments/0190d7a1-0000-7000-8000-000000000000")
        .await;
    problem(missing, StatusCode::NOT_FOUND).await;
}

/// The response's `Content-Type`, `""` when absent.
pub fn content_type(response: &reqwest::Response) -> String {
    response
        .headers()
        .get("content-type")
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default()
        .to_owned()
}

/// Assert a problem+json response with `status` and return its body.
pub async fn problem(response: reqwest::Response, status: reqwest::StatusCode) -> Value {
    assert_eq!(response.status(), status);
    assert_eq!(content_type(&response), "application/problem+json");
    let body: Value = response.json().await.expect("a JSON problem");
    assert_eq!(body["status"], json!(status.as_u16()));
    assert!(body["type"].as_str().is_some_and(|t| !t.is_empty()));
    assert!(body["title"].as_str().is_some_and(|t| !t.is_empty()));
    assert!(body["detail"].as_str().is_some_and(|t| !t.is_empty()));
    assert!(body["errors"].is_array());
    body
}

/// The pointers of a 422 problem.
pub fn pointers(problem: &Value) -> Vec<String> {
    problem["errors"]
        .as_array()
        .expect("an errors array")
        .iter()
        .map(|e| e["pointer"].as_str().expect("a pointer").to_owned())
        .collect()
}

/// Send `method path` and return the pointers of the 422 `validation` problem it must get,
/// each with a detail.
pub async fn parameter_problem(
    client: &reqwest::Client,
    method: reqwest::Method,
    url: String,
) -> Vec<String> {
    let response = client.request(method, url).send().await.expect("sent");
    let body = problem(response, reqwest::StatusCode::UNPROCESSABLE_ENTITY).await;
    assert_eq!(
        body["type"],
        json!("https://tdsteer.invalid/problems/validation")
    );
    for e in body["errors"].as_array().expect("errors") {
        assert!(e["detail"].as_str().is_some_and(|d| !d.is_empty()), "{e}");
    }
    pointers(&body)
}
