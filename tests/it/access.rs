//! Access control over real sockets: API keys and their scopes, the open paths, the `Host`
//! and `Origin` checks, the WebSocket stream, `tdsteer keys new` and the refusal to serve a
//! public address without keys (the real binary).

use crate::common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{TestApp, empty_snapshot, problem};
use reqwest::{Method, StatusCode};
use serde_json::json;
use tdsteer::service::auth::{Scope, new_key};

struct Keyed {
    app: TestApp,
    read: String,
    write: String,
}

async fn keyed() -> Keyed {
    let (read, read_line) = new_key(Scope::Read, "reader");
    let (write, write_line) = new_key(Scope::Write, "writer");
    let app = TestApp::builder()
        .configure(move |c| c.api_keys = Some(format!("{read_line};{write_line}")))
        .spawn()
        .await;
    Keyed { app, read, write }
}

#[tokio::test]
async fn writes_need_a_write_key_and_reads_a_read_key() {
    let k = keyed().await;
    let app = &k.app;
    let path = "/v1/drivers";
    let url = app.url(path);
    let body = json!({"name": "keyed"});

    // No key: 401 with the challenge.
    let response = app
        .client
        .post(&url)
        .json(&body)
        .send()
        .await
        .expect("sent");
    assert_eq!(
        response
            .headers()
            .get("www-authenticate")
            .and_then(|v| v.to_str().ok()),
        Some("Bearer realm=\"tdsteer\"")
    );
    let p = problem(response, StatusCode::UNAUTHORIZED).await;
    assert_eq!(
        p["type"],
        json!("https://tdsteer.invalid/problems/unauthorized")
    );
    problem(app.get("/v1/drivers").await, StatusCode::UNAUTHORIZED).await;

    // An unknown key: 401.
    let (stranger, _) = new_key(Scope::Write, "");
    let response = app.send_as(Method::GET, path, &stranger, None).await;
    problem(response, StatusCode::UNAUTHORIZED).await;

    // A read key reads, and gets 403 writing; nothing is written.
    let response = app.send_as(Method::GET, path, &k.read, None).await;
    assert_eq!(response.status(), StatusCode::OK);
    let response = app.send_as(Method::POST, path, &k.read, Some(&body)).await;
    let p = problem(response, StatusCode::FORBIDDEN).await;
    assert!(
        p["detail"].as_str().is_some_and(|d| d.contains("`write`")),
        "{p}"
    );
    let listed: serde_json::Value = app
        .send_as(Method::GET, path, &k.read, None)
        .await
        .json()
        .await
        .expect("JSON");
    assert_eq!(listed["drivers"], json!([]), "{listed}");

    // A write key writes and reads.
    let response = app.send_as(Method::POST, path, &k.write, Some(&body)).await;
    assert_eq!(response.status(), StatusCode::CREATED);
    let id = response.json::<serde_json::Value>().await.expect("JSON")["id"]
        .as_str()
        .expect("an id")
        .to_owned();
    let response = app
        .send_as(Method::DELETE, &format!("/v1/drivers/{id}"), &k.read, None)
        .await;
    problem(response, StatusCode::FORBIDDEN).await;
    let response = app
        .send_as(Method::GET, &format!("/v1/drivers/{id}"), &k.write, None)
        .await;
    assert_eq!(response.status(), StatusCode::OK);

    // Evaluating a snapshot writes an evaluation: write scope.
    let response = app
        .send_as(
            Method::POST,
            "/v1/snapshots/evaluate",
            &k.read,
            Some(&empty_snapshot()),
        )
        .await;
    problem(response, StatusCode::FORBIDDEN).await;
    let response = app
        .send_as(
            Method::POST,
            "/v1/snapshots/evaluate",
            &k.write,
            Some(&empty_snapshot()),
        )
        .await;
    assert_eq!(response.status(), StatusCode::OK);
}

#[tokio::test]
async fn probes_and_docs_are_open_with_keys() {
    let k = keyed().await;
    for path in ["/healthz", "/readyz", "/openapi.json", "/docs/"] {
        let response = k.app.get(path).await;
        assert_eq!(response.status(), StatusCode::OK, "{path}");
    }
    let document: serde_json::Value = k.app.get("/openapi.json").await.json().await.expect("JSON");
    assert_eq!(
        document["components"]["securitySchemes"]["api_key"]["scheme"],
        json!("bearer")
    );
    assert_eq!(
        document["paths"]["/v1/jobs"]["post"]["security"],
        json!([{"api_key": []}])
    );
    assert!(document["paths"]["/healthz"]["get"]["security"].is_null());
    assert!(document["paths"]["/v1/jobs"]["post"]["responses"]["401"].is_object());
}

#[tokio::test]
async fn without_keys_nothing_needs_one() {
    let app = TestApp::spawn().await;
    let response = app
        .client
        .post(app.url("/v1/drivers"))
        .json(&json!({"name": "open"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::CREATED);
}

#[tokio::test]
async fn a_foreign_host_is_refused_keys_or_not() {
    let app = TestApp::spawn().await;
    // DNS rebinding: the browser sends the attacker's name.
    let response = app
        .get_with(
            "/v1/jobs",
            "host",
            &format!("rebind.example:{}", app.addr.port()),
        )
        .await;
    let p = problem(response, StatusCode::MISDIRECTED_REQUEST).await;
    assert!(
        p["detail"]
            .as_str()
            .is_some_and(|d| d.contains("rebind.example")),
        "{p}"
    );
    for host in ["localhost", "127.0.0.1:1", "[::1]:8080"] {
        let response = app.get_with("/v1/jobs", "host", host).await;
        assert_eq!(response.status(), StatusCode::OK, "{host}");
    }
    // The probes answer whatever the Host (orchestrators probe by address).
    let response = app.get_with("/healthz", "host", "10.1.2.3:8080").await;
    assert_eq!(response.status(), StatusCode::OK);

    // A configured list replaces the default.
    let app = TestApp::builder()
        .configure(|c| c.allowed_hosts = vec!["tdsteer.internal".to_owned()])
        .spawn()
        .await;
    let response = app.get("/v1/jobs").await;
    problem(response, StatusCode::MISDIRECTED_REQUEST).await;
    let response = app
        .get_with("/v1/jobs", "host", "TDSTEER.internal:443")
        .await;
    assert_eq!(response.status(), StatusCode::OK);
}

#[tokio::test]
async fn a_cross_site_form_post_is_refused() {
    let app = TestApp::spawn().await;
    // What a foreign page's <form method=post enctype=multipart/form-data> sends: no
    // preflight, its own Origin.
    let form = reqwest::multipart::Form::new().text("name", "from a form");
    let response = app
        .client
        .post(app.url("/v1/drivers"))
        .header("origin", "https://evil.example")
        .multipart(form)
        .send()
        .await
        .expect("sent");
    let p = problem(response, StatusCode::FORBIDDEN).await;
    assert!(
        p["detail"]
            .as_str()
            .is_some_and(|d| d.contains("evil.example")),
        "{p}"
    );
    let response = app
        .client
        .delete(app.url("/v1/jobs/00000000-0000-0000-0000-000000000000"))
        .header("origin", "null")
        .send()
        .await
        .expect("sent");
    problem(response, StatusCode::FORBIDDEN).await;
    // The service's own page (the docs UI) may.
    let response = app
        .client
        .post(app.url("/v1/drivers"))
        .header("origin", format!("http://{}", app.addr))
        .json(&json!({"name": "from the docs"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(response.status(), StatusCode::CREATED);
    // And an allowed one.
    let app = TestApp::builder()
        .configure(|c| c.allowed_origins = vec!["https://app.example".to_owned()])
        .spawn()
        .await;
    let response = app
        .get_with("/v1/jobs", "origin", "https://app.example")
        .await;
    assert_eq!(response.status(), StatusCode::OK);
}

#[tokio::test]
async fn the_stream_needs_a_write_key_and_its_own_origin() {
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let k = keyed().await;
    let url = format!("ws://{}/v1/sessions/s/stream", k.app.addr);
    let attempt = |key: Option<String>, origin: Option<&'static str>| {
        let mut request = url.clone().into_client_request().expect("a request");
        if let Some(key) = key {
            request.headers_mut().insert(
                "authorization",
                format!("Bearer {key}").parse().expect("a header"),
            );
        }
        if let Some(origin) = origin {
            request
                .headers_mut()
                .insert("origin", origin.parse().expect("a header"));
        }
        tokio_tungstenite::connect_async(request)
    };
    let status = |r: Result<_, tokio_tungstenite::tungstenite::Error>| match r {
        Ok((_, response)) => {
            let response: tokio_tungstenite::tungstenite::handshake::client::Response = response;
            response.status().as_u16()
        }
        Err(tokio_tungstenite::tungstenite::Error::Http(response)) => response.status().as_u16(),
        Err(e) => panic!("not an HTTP answer: {e}"),
    };
    assert_eq!(status(attempt(None, None).await), 401);
    assert_eq!(status(attempt(Some(k.read.clone()), None).await), 403);
    assert_eq!(
        status(attempt(Some(k.write.clone()), Some("https://evil.example")).await),
        403
    );
    assert_eq!(status(attempt(Some(k.write.clone()), None).await), 101);
}

/// `tdsteer keys new` prints a key and a line; a real `serve` given the line in a file
/// admits the key, refuses others and takes its keys from a mounted-secret-style file.
#[tokio::test]
async fn keys_new_makes_a_key_the_service_admits() {
    let output = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(["keys", "new", "--scope", "write", "--label", "ci"])
        .output()
        .expect("the binary runs");
    assert!(output.status.success());
    let text = String::from_utf8(output.stdout).expect("UTF-8");
    let mut lines = text.lines();
    let key = lines.next().expect("a key").to_owned();
    let line = lines.next().expect("a line").to_owned();
    assert!(key.starts_with("tdsk_"), "{key}");
    assert!(
        line.starts_with("write ") && line.ends_with(" ci"),
        "{line}"
    );
    assert!(
        !line.contains(&key),
        "the line must not hold the key itself"
    );

    let dir = tempfile::tempdir().expect("a directory");
    let keys_file = dir.path().join("keys");
    std::fs::write(&keys_file, format!("# mounted secret\n{line}\n")).expect("written");
    let port = common::free_port();
    let mut child = common::serve_command(port, &dir.path().join("k.db"))
        .arg("--api-keys-file")
        .arg(&keys_file)
        .stderr(Stdio::null())
        .spawn()
        .expect("serve starts");
    let client = reqwest::Client::new();
    let base = format!("http://127.0.0.1:{port}");
    common::wait_ready(&client, &base).await;
    let without = client
        .get(format!("{base}/v1/jobs"))
        .send()
        .await
        .expect("sent");
    let with = client
        .get(format!("{base}/v1/jobs"))
        .bearer_auth(&key)
        .send()
        .await
        .expect("sent");
    let _ = child.kill();
    let _ = child.wait();
    assert_eq!(without.status(), StatusCode::UNAUTHORIZED);
    assert_eq!(with.status(), StatusCode::OK);
}

/// A public address without keys is refused before anything is created, unless the
/// operator says `--insecure-no-auth`.
#[test]
fn a_public_address_without_keys_is_refused() {
    let dir = tempfile::tempdir().expect("a directory");
    let db = dir.path().join("public.db");
    let output = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(["serve", "--addr", "0.0.0.0:0"])
        .arg("--database")
        .arg(format!("sqlite://{}", db.display()))
        .env_remove("TDSTEER_API_KEYS")
        .env_remove("TDSTEER_API_KEYS_FILE")
        .env_remove("TDSTEER_INSECURE_NO_AUTH")
        .output()
        .expect("the binary runs");
    assert!(!output.status.success());
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("--insecure-no-auth"), "{stderr}");
    assert!(!db.exists(), "nothing is created before the refusal");

    let mut child = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(["serve", "--addr", "0.0.0.0:0", "--insecure-no-auth"])
        .arg("--database")
        .arg(format!("sqlite://{}", db.display()))
        .env_remove("TDSTEER_API_KEYS")
        .env_remove("TDSTEER_API_KEYS_FILE")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("serve starts");
    let deadline = Instant::now() + Duration::from_secs(20);
    while !db.exists() {
        assert!(
            child.try_wait().expect("waitable").is_none(),
            "the insecure flag must let it start"
        );
        assert!(Instant::now() < deadline, "no database created");
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// The compose file takes the keys from a mounted secret and leaves the insecure flag off
/// (commented, with its warning); the image says how keys are given.
#[test]
fn compose_takes_keys_from_a_mounted_secret() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let compose = std::fs::read_to_string(root.join("docker/compose.yaml")).expect("compose");
    assert!(compose.contains("TDSTEER_API_KEYS_FILE: /run/secrets/tdsteer_api_keys"));
    assert!(compose.contains("secrets:\n  tdsteer_api_keys:\n    file: ./api_keys"));
    assert!(
        !compose
            .lines()
            .any(|l| l.trim_start().starts_with("TDSTEER_INSECURE_NO_AUTH")),
        "the insecure flag must not be on by default"
    );
    assert!(compose.contains("ANYONE WHO REACHES THE PORT CAN READ"));
    let dockerfile = std::fs::read_to_string(root.join("docker/Dockerfile")).expect("Dockerfile");
    assert!(dockerfile.contains("TDSTEER_API_KEYS_FILE"));
}
