//! The server's bounds over real sockets: slowloris heads and idle keep-alive connections
//! closed after the header timeout, stalled and dripping bodies answered 408, the
//! connection cap making room by closing the longest-idle connection, and SIGTERM with
//! stalled clients ending within the shutdown bound (the real binary).

use crate::common;
use crate::common::free_port;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::TestApp;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;

/// Read until the peer closes (or resets); the bytes read and when it closed.
async fn read_until_closed(stream: &mut TcpStream, limit: Duration) -> (Vec<u8>, Instant) {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + limit;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, stream.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return (out, Instant::now()),
            Ok(Ok(n)) => out.extend_from_slice(&buf[..n]),
            Err(_) => panic!(
                "still open after {limit:?}; read so far: {:?}",
                String::from_utf8_lossy(&out)
            ),
        }
    }
}

#[tokio::test]
async fn a_slowloris_head_is_cut_at_the_header_timeout() {
    let app = TestApp::builder()
        .configure(|c| c.header_read_timeout = Duration::from_millis(600))
        .spawn()
        .await;
    let mut stream = TcpStream::connect(app.addr).await.expect("connects");
    let started = Instant::now();
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n")
        .await
        .expect("written");
    // A header line every 100 ms, never the blank line that ends the head.
    let mut closed_at = None;
    for i in 0..40 {
        tokio::time::sleep(Duration::from_millis(100)).await;
        if stream
            .write_all(format!("X-Slow-{i}: 1\r\n").as_bytes())
            .await
            .is_err()
        {
            closed_at = Some(Instant::now());
            break;
        }
        let mut probe = [0u8; 64];
        if let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(1), stream.read(&mut probe)).await
        {
            // 0: closed; anything else: hyper's 408 before closing.
            assert!(
                n == 0 || String::from_utf8_lossy(&probe[..n]).starts_with("HTTP/1.1 408"),
                "{:?}",
                String::from_utf8_lossy(&probe[..n])
            );
            closed_at = Some(Instant::now());
            break;
        }
    }
    let elapsed = closed_at.expect("the connection was closed") - started;
    assert!(
        elapsed >= Duration::from_millis(550) && elapsed < Duration::from_millis(2500),
        "closed after {elapsed:?}, the header timeout is 600 ms"
    );
}

#[tokio::test]
async fn an_idle_keep_alive_connection_is_closed() {
    let app = TestApp::builder()
        .configure(|c| c.header_read_timeout = Duration::from_millis(500))
        .spawn()
        .await;
    let mut stream = TcpStream::connect(app.addr).await.expect("connects");
    stream
        .write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n")
        .await
        .expect("written");
    let mut buf = [0u8; 1024];
    let n = stream.read(&mut buf).await.expect("an answer");
    assert!(String::from_utf8_lossy(&buf[..n]).starts_with("HTTP/1.1 200"));
    let answered = Instant::now();
    let (rest, closed) = read_until_closed(&mut stream, Duration::from_secs(5)).await;
    assert!(rest.is_empty(), "{:?}", String::from_utf8_lossy(&rest));
    let idle = closed - answered;
    assert!(
        idle >= Duration::from_millis(400) && idle < Duration::from_millis(2000),
        "closed after {idle:?} idle"
    );
}

#[tokio::test]
async fn a_stalled_body_gets_408_and_the_connection_closes() {
    let app = TestApp::builder()
        .configure(|c| c.body_read_timeout = Duration::from_millis(400))
        .spawn()
        .await;
    let mut stream = TcpStream::connect(app.addr).await.expect("connects");
    let started = Instant::now();
    stream
        .write_all(
            b"POST /v1/drivers HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n\
              Content-Length: 100\r\n\r\n{\"name\":",
        )
        .await
        .expect("written");
    let (answer, closed) = read_until_closed(&mut stream, Duration::from_secs(5)).await;
    let text = String::from_utf8_lossy(&answer);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(text.contains("application/problem+json"), "{text}");
    assert!(text.contains("--body-read-timeout"), "{text}");
    let elapsed = closed - started;
    assert!(
        elapsed >= Duration::from_millis(350) && elapsed < Duration::from_secs(3),
        "{elapsed:?}"
    );
    assert_eq!(
        app.state
            .server
            .body_timeouts
            .load(std::sync::atomic::Ordering::Relaxed),
        1
    );
}

#[tokio::test]
async fn a_dripping_body_gets_408_at_the_request_timeout() {
    let app = TestApp::builder()
        .configure(|c| {
            c.body_read_timeout = Duration::from_secs(10);
            c.request_timeout = Duration::from_millis(700);
        })
        .spawn()
        .await;
    let mut stream = TcpStream::connect(app.addr).await.expect("connects");
    let started = Instant::now();
    stream
        .write_all(
            b"POST /v1/drivers HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n\
              Content-Length: 100\r\n\r\n",
        )
        .await
        .expect("written");
    // One byte every 100 ms: never a stall, always too slow.
    let answer = loop {
        tokio::time::sleep(Duration::from_millis(100)).await;
        let _ = stream.write_all(b" ").await;
        let mut buf = [0u8; 4096];
        if let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(1), stream.read(&mut buf)).await
        {
            break String::from_utf8_lossy(&buf[..n]).into_owned();
        }
        assert!(started.elapsed() < Duration::from_secs(5), "no answer");
    };
    assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
    assert!(answer.contains("--request-timeout"), "{answer}");
    let elapsed = started.elapsed();
    assert!(elapsed >= Duration::from_millis(650), "{elapsed:?}");
}

#[tokio::test]
async fn at_the_connection_cap_the_longest_idle_connection_makes_room() {
    let app = TestApp::builder()
        .configure(|c| {
            c.max_connections = 4;
            c.header_read_timeout = Duration::from_secs(30);
        })
        .spawn()
        .await;
    let mut idle = Vec::new();
    for _ in 0..4 {
        idle.push(TcpStream::connect(app.addr).await.expect("connects"));
        // Accepted in order, so the first is the longest idle.
        tokio::time::sleep(Duration::from_millis(30)).await;
    }
    let client = reqwest::Client::new();
    // Two seconds, against the 30 s header timeout the idle connections would otherwise
    // hold their places for: the answer came because one of them was evicted.
    let response = tokio::time::timeout(
        Duration::from_secs(2),
        client.get(app.url("/healthz")).send(),
    )
    .await
    .expect("answered while four idle connections hold the cap")
    .expect("sent");
    assert_eq!(response.status(), 200);
    let (_, _) = read_until_closed(&mut idle[0], Duration::from_secs(2)).await;
    assert!(
        app.state
            .server
            .evicted
            .load(std::sync::atomic::Ordering::Relaxed)
            >= 1
    );
}

/// SIGTERM while one client is stalled mid-body (a request in progress that will never
/// complete) and another mid-head: the process exits within the shutdown bound.
#[tokio::test]
async fn sigterm_with_stalled_clients_exits_within_the_bound() {
    let dir = tempfile::tempdir().expect("a directory");
    let port = free_port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args(["serve", "--addr", &format!("127.0.0.1:{port}")])
        .arg("--database")
        .arg(format!("sqlite://{}", dir.path().join("t.db").display()))
        .args([
            "--shutdown-timeout",
            "2s",
            "--header-read-timeout",
            "60s",
            "--body-read-timeout",
            "60s",
            "--request-timeout",
            "60s",
        ])
        .env_remove("TDSTEER_API_KEYS")
        .env_remove("TDSTEER_API_KEYS_FILE")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("serve starts");
    let addr = format!("127.0.0.1:{port}");
    // Ready, not merely listening: the port is bound before the database is opened, and
    // SIGTERM is the service's to handle only once it serves.
    let client = reqwest::Client::new();
    let base = format!("http://{addr}");
    crate::common::wait_ready(&client, &base).await;
    let mut body = TcpStream::connect(&addr).await.expect("connects");
    body.write_all(
        b"POST /v1/drivers HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n\
          Content-Length: 1000\r\n\r\n{\"name\":",
    )
    .await
    .expect("written");
    let mut head = TcpStream::connect(&addr).await.expect("connects");
    head.write_all(b"GET /v1/jobs HTTP/1.1\r\nHost: loc")
        .await
        .expect("written");
    // Both stalled connections accepted (the probe's own is the third open one).
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let metrics = client
            .get(format!("{base}/metrics"))
            .send()
            .await
            .expect("metrics")
            .text()
            .await
            .expect("a body");
        let open = metrics
            .lines()
            .find_map(|l| l.strip_prefix("tdsteer_connections_open "))
            .and_then(|v| v.trim().parse::<f64>().ok())
            .unwrap_or(0.0);
        if open >= 3.0 {
            break;
        }
        assert!(Instant::now() < deadline, "{open} connections open");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    drop(client);
    assert!(child.try_wait().expect("waitable").is_none());

    let pid = i32::try_from(child.id()).expect("a pid");
    // SAFETY: kill(2) on the child's pid with SIGTERM; no memory is involved.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let signalled = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().expect("waitable") {
            break status;
        }
        if signalled.elapsed() > Duration::from_secs(15) {
            let _ = child.kill();
            panic!("still running 15 s after SIGTERM with a 2 s shutdown bound");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let took = signalled.elapsed();
    assert!(status.success(), "{status:?}");
    // The stalled body holds a request in progress, so the server waits out its bound
    // (then closes the database: milliseconds, up to 5 s on a stalled disk).
    assert!(
        took >= Duration::from_millis(1800) && took < Duration::from_millis(7500),
        "exited {took:?} after SIGTERM"
    );
    drop((body, head));
}
