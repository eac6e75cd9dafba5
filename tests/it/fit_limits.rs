//! Issue 16 item 3 for fits: the fit route's own body limit, its cap on fits at once and its
//! memory budget, all answered before the body is read. Raw sockets, so that "before the body is read"
//! is what is tested: the request's head goes out, no byte of its body does, and the answer
//! must still come.

use crate::common;

use std::time::Duration;

use common::TestApp;
use reqwest::StatusCode;
use serde_json::json;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

async fn create(app: &TestApp) -> String {
    let r = app
        .client
        .post(app.url("/v1/drivers"))
        .json(&json!({"name": "limits"}))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::CREATED);
    let v: serde_json::Value = r.json().await.expect("json");
    v["id"].as_str().expect("an id").to_owned()
}

/// Open a connection and send a fit's head declaring `length` body bytes, then `body_start`.
async fn send_head(app: &TestApp, id: &str, length: u64, body_start: &[u8]) -> TcpStream {
    let mut s = TcpStream::connect(app.addr).await.expect("connects");
    let head = format!(
        "POST /v1/drivers/{id}/fits HTTP/1.1\r\nhost: {}\r\ncontent-type: application/json\r\n\
         content-length: {length}\r\n\r\n",
        app.addr
    );
    s.write_all(head.as_bytes()).await.expect("head sent");
    s.write_all(body_start).await.expect("body start sent");
    s
}

/// Read a response's head (up to the blank line), within 10 s.
async fn read_head(s: &mut TcpStream) -> String {
    let mut buf = Vec::new();
    let mut byte = [0u8; 1024];
    tokio::time::timeout(Duration::from_secs(10), async {
        while !buf.windows(4).any(|w| w == b"\r\n\r\n") {
            let n = s.read(&mut byte).await.expect("reads");
            assert!(
                n > 0,
                "closed before a response: {:?}",
                String::from_utf8_lossy(&buf)
            );
            buf.extend_from_slice(&byte[..n]);
        }
    })
    .await
    .expect("an answer within 10 s, with the body unsent");
    String::from_utf8_lossy(&buf).to_ascii_lowercase()
}

#[tokio::test]
async fn an_oversized_content_length_is_413_before_the_body_is_read() {
    let limit = 1_000_000usize;
    let app = TestApp::builder()
        .configure(move |c| c.max_fit_body_bytes = limit)
        .spawn()
        .await;
    let id = create(&app).await;
    let mut s = send_head(&app, &id, limit as u64 + 1, b"").await;
    let head = read_head(&mut s).await;
    assert!(head.starts_with("http/1.1 413"), "{head}");
    assert!(head.contains("application/problem+json"), "{head}");
    // At the limit exactly, the head alone is not refused: the server waits for the body.
    let mut s = send_head(&app, &id, limit as u64, b"").await;
    let mut byte = [0u8; 1];
    let early = tokio::time::timeout(Duration::from_millis(500), s.read(&mut byte)).await;
    assert!(early.is_err(), "no answer before the body at the limit");
}

#[tokio::test]
async fn a_streamed_body_over_the_limit_is_413() {
    // No Content-Length (chunked): the limit cuts the body as it arrives.
    let limit = 100_000usize;
    let app = TestApp::builder()
        .configure(move |c| c.max_fit_body_bytes = limit)
        .spawn()
        .await;
    let id = create(&app).await;
    let chunks: Vec<Result<Vec<u8>, std::io::Error>> = std::iter::once(
        br#"{"environment": {"builtin": "ninety_degree_turn"}, "samples": ["#.to_vec(),
    )
    .chain((0..200).map(|_| vec![b' '; 1000]))
    .map(Ok)
    .collect();
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .header("content-type", "application/json")
        .body(reqwest::Body::wrap_stream(futures::stream::iter(chunks)))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::PAYLOAD_TOO_LARGE);
    let v: serde_json::Value = r.json().await.expect("a problem");
    assert!(
        v["detail"].as_str().is_some_and(|d| d.contains("100000")),
        "{v}"
    );
}

#[tokio::test]
async fn a_fit_over_the_cap_is_503_with_retry_after_before_its_body_is_read() {
    let app = TestApp::builder()
        .configure(|c| c.max_concurrent_fits = 1)
        .spawn()
        .await;
    let id = create(&app).await;
    // A first fit whose body stalls after its first bytes: it holds the only permit.
    let mut first = send_head(&app, &id, 1_000_000, br#"{"environment": "#).await;
    tokio::time::timeout(Duration::from_secs(10), async {
        while app.state.fits.available_permits() > 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the first fit starts");
    // A second: its head only. The answer comes without a byte of its body.
    let mut second = send_head(&app, &id, 1_000_000, b"").await;
    let head = read_head(&mut second).await;
    assert!(head.starts_with("http/1.1 503"), "{head}");
    assert!(head.contains("retry-after: 2"), "{head}");
    assert!(head.contains("application/problem+json"), "{head}");
    // The first fit, once its body ends (badly here), frees the permit: a 4xx, not a 503.
    first.write_all(b"1}").await.expect("sent");
    first.shutdown().await.expect("half-closed");
    tokio::time::timeout(Duration::from_secs(10), async {
        while app.state.fits.available_permits() == 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the permit comes back");
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .json(&json!({"samples": []}))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
}

#[tokio::test]
async fn a_fit_over_the_memory_budget_is_503_before_its_body_is_read_while_a_small_one_runs() {
    // A budget of 10 MiB; a JSON body is estimated at twice its length.
    let budget = 10 * 1024 * 1024usize;
    let app = TestApp::builder()
        .configure(move |c| {
            c.max_concurrent_fits = 4;
            c.fit_memory_budget = budget;
        })
        .spawn()
        .await;
    let id = create(&app).await;
    let memory = app.state.fit_memory.clone().expect("a budget");
    let total = memory.available_permits();
    assert_eq!(total, budget / 1024);
    // A first fit of 4 MB (estimated 8 MB) stalls after its first bytes.
    let mut first = send_head(&app, &id, 4_000_000, br#"{"environment": "#).await;
    tokio::time::timeout(Duration::from_secs(10), async {
        while memory.available_permits() == total {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the first fit starts");
    let held = total - memory.available_permits();
    assert_eq!(held, 8_000_000usize.div_ceil(1024), "its estimate is held");
    // A second of 2 MB (4 MB more: over the budget) is refused on its head alone.
    let mut second = send_head(&app, &id, 2_000_000, b"").await;
    let head = read_head(&mut second).await;
    assert!(head.starts_with("http/1.1 503"), "{head}");
    assert!(head.contains("retry-after: 2"), "{head}");
    assert!(head.contains("application/problem+json"), "{head}");
    // The problem's body (its start may have come with the head): the kind and the flag.
    let mut text = head.clone();
    let mut byte = [0u8; 1024];
    tokio::time::timeout(Duration::from_secs(10), async {
        while !text.contains("\"errors\"") {
            let n = second.read(&mut byte).await.expect("reads");
            assert!(n > 0, "closed before the problem's body: {text}");
            text.push_str(&String::from_utf8_lossy(&byte[..n]).to_ascii_lowercase());
        }
    })
    .await
    .expect("the problem's body within 10 s");
    assert!(
        text.contains("fits-busy") && text.contains("--fit-memory-budget"),
        "{text}"
    );
    // A small one (100 kB, estimated 200 kB) still fits beside the first: it is admitted and
    // its (bad) body read, answered 422, not 503.
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .json(&json!({"samples": [], "pad": "x".repeat(99_000)}))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
    // The first fit ends (badly): its estimate comes back, and the 2 MB one is admitted.
    first.write_all(b"1}").await.expect("sent");
    first.shutdown().await.expect("half-closed");
    tokio::time::timeout(Duration::from_secs(10), async {
        while memory.available_permits() < total {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the budget comes back whole");
    let r = app
        .client
        .post(app.url(&format!("/v1/drivers/{id}/fits")))
        .json(&json!({"samples": [], "pad": "x".repeat(1_990_000)}))
        .send()
        .await
        .expect("sent");
    assert_eq!(r.status(), StatusCode::UNPROCESSABLE_ENTITY);
}

#[tokio::test]
async fn a_fit_estimated_over_the_whole_budget_runs_alone() {
    // A budget smaller than one body's estimate: such a fit takes the whole budget, so it is
    // admitted when nothing else runs (it could never be otherwise) and nothing runs beside it.
    let app = TestApp::builder()
        .configure(|c| {
            c.max_concurrent_fits = 4;
            c.fit_memory_budget = 1024 * 1024;
        })
        .spawn()
        .await;
    let id = create(&app).await;
    let memory = app.state.fit_memory.clone().expect("a budget");
    let mut first = send_head(&app, &id, 3_000_000, br#"{"environment": "#).await;
    tokio::time::timeout(Duration::from_secs(10), async {
        while memory.available_permits() > 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the large fit is admitted and holds the whole budget");
    let mut small = send_head(&app, &id, 1_000, b"").await;
    let head = read_head(&mut small).await;
    assert!(head.starts_with("http/1.1 503"), "{head}");
    first.write_all(b"1}").await.expect("sent");
    first.shutdown().await.expect("half-closed");
    tokio::time::timeout(Duration::from_secs(10), async {
        while memory.available_permits() == 0 {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await
    .expect("the budget comes back");
}
