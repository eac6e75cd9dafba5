//! Compiled load client for the server's slow-client limit (issue 16): `--slow` connections
//! that send a request head one header line every `--interval` seconds and never finish it,
//! beside `GET /healthz` at a fixed `--rate` over `--connections` keep-alive connections.
//!
//! Each normal request has a scheduled time (connection w sends its i-th request at
//! start + (i·connections + w)/rate) and its latency is measured from that time, so a
//! stalled server is charged for the requests it delayed. The Python client of
//! benches/limits/load.py measured its own event loop: a p99 of 18 ms with a single slow
//! connection. This one runs on one thread of its own and prints its CPU share.
//!
//! Run against a service (benches/limits/run.sh slowloris-compiled starts one):
//!
//! ```sh
//! cargo bench --bench slowloris_load -- --addr 127.0.0.1:8080 --slow 1000 --rate 1000 --seconds 20
//! ```

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::Mutex;

#[path = "common/client.rs"]
mod client;

const REQUEST: &[u8] = b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n";

struct Options {
    addr: String,
    slow: usize,
    interval: f64,
    rate: f64,
    seconds: f64,
    connections: usize,
    header_timeout: f64,
}

fn options() -> Options {
    let mut o = Options {
        addr: "127.0.0.1:8080".to_owned(),
        slow: 1000,
        interval: 5.0,
        rate: 1000.0,
        seconds: 20.0,
        connections: 32,
        header_timeout: 10.0,
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || args.next().unwrap_or_default();
        match arg.as_str() {
            "--addr" => o.addr = value(),
            "--slow" => o.slow = value().parse().unwrap_or(o.slow),
            "--interval" => o.interval = value().parse().unwrap_or(o.interval),
            "--rate" => o.rate = value().parse().unwrap_or(o.rate),
            "--seconds" => o.seconds = value().parse().unwrap_or(o.seconds),
            "--connections" => o.connections = value().parse().unwrap_or(o.connections).max(1),
            "--header-timeout" => o.header_timeout = value().parse().unwrap_or(o.header_timeout),
            // `cargo bench` appends `--bench`.
            _ => {}
        }
    }
    o
}

/// Raise the soft limit on open files to the hard one (a thousand slow sockets need it).
fn raise_nofile() {
    // SAFETY: getrlimit/setrlimit only read and write the struct passed.
    unsafe {
        let mut l = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut l) == 0 && l.rlim_cur < l.rlim_max {
            l.rlim_cur = l.rlim_max;
            libc::setrlimit(libc::RLIMIT_NOFILE, &l);
        }
    }
}

/// A slow client: connect, send a request line and then one header line every `interval`,
/// until the server closes the connection. Returns how long the server took to close it,
/// or `None` when it could not connect.
async fn slow_client(addr: String, interval: Duration, give_up: Duration) -> Option<f64> {
    let mut s = TcpStream::connect(&addr).await.ok()?;
    let start = Instant::now();
    if s.write_all(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n")
        .await
        .is_err()
    {
        return Some(start.elapsed().as_secs_f64());
    }
    let mut buf = [0u8; 1024];
    let mut i = 0usize;
    loop {
        if start.elapsed() > give_up {
            return None;
        }
        match tokio::time::timeout(interval, s.read(&mut buf)).await {
            // Closed (EOF, or a 408 then EOF on the next read) or reset.
            Ok(Ok(0)) | Ok(Err(_)) => break,
            Ok(Ok(_)) => continue,
            Err(_) => {}
        }
        if s.write_all(format!("X-Slow-{i}: 1\r\n").as_bytes())
            .await
            .is_err()
        {
            break;
        }
        i += 1;
    }
    Some(start.elapsed().as_secs_f64())
}

/// Read one response with a `Content-Length` body from `s` into `buf` (which keeps what
/// follows it); its status code.
async fn read_response(s: &mut TcpStream, buf: &mut Vec<u8>) -> std::io::Result<u16> {
    let bad = |what: &str| std::io::Error::new(std::io::ErrorKind::InvalidData, what.to_owned());
    loop {
        if let Some(end) = buf.windows(4).position(|w| w == b"\r\n\r\n") {
            let head = std::str::from_utf8(&buf[..end]).map_err(|_| bad("head not UTF-8"))?;
            let status: u16 = head
                .split(' ')
                .nth(1)
                .and_then(|c| c.parse().ok())
                .ok_or_else(|| bad("no status"))?;
            let length: usize = head
                .split("\r\n")
                .find_map(|l| {
                    let (k, v) = l.split_once(':')?;
                    k.eq_ignore_ascii_case("content-length")
                        .then(|| v.trim().parse().ok())?
                })
                .unwrap_or(0);
            let total = end + 4 + length;
            while buf.len() < total {
                let mut chunk = [0u8; 4096];
                let n = s.read(&mut chunk).await?;
                if n == 0 {
                    return Err(bad("closed mid-body"));
                }
                buf.extend_from_slice(&chunk[..n]);
            }
            buf.drain(..total);
            return Ok(status);
        }
        let mut chunk = [0u8; 4096];
        let n = s.read(&mut chunk).await?;
        if n == 0 {
            return Err(bad("closed"));
        }
        buf.extend_from_slice(&chunk[..n]);
    }
}

/// The normal requests' schedule and what they record.
struct Schedule {
    addr: String,
    connections: usize,
    rate: f64,
    start: Instant,
    count: usize,
    latencies: Mutex<Vec<f64>>,
    errors: AtomicUsize,
}

/// Connection `w` of the schedule's: its requests at start + (i·connections + w)/rate; each
/// latency (from its scheduled time) or an error.
async fn normal_connection(schedule: Arc<Schedule>, w: usize) {
    let sch = &*schedule;
    let mut conn: Option<TcpStream> = None;
    let mut buf = Vec::with_capacity(4096);
    let mut mine = Vec::with_capacity(sch.count / sch.connections + 1);
    let mut k = w;
    while k < sch.count {
        let due = sch.start + Duration::from_secs_f64(k as f64 / sch.rate);
        tokio::time::sleep_until(due.into()).await;
        let result = async {
            if conn.is_none() {
                conn = Some(TcpStream::connect(&sch.addr).await?);
                buf.clear();
            }
            let s = conn
                .as_mut()
                .ok_or_else(|| std::io::Error::other("no connection"))?;
            s.write_all(REQUEST).await?;
            read_response(s, &mut buf).await
        }
        .await;
        match result {
            Ok(200) => mine.push(due.elapsed().as_secs_f64()),
            Ok(_) => {
                sch.errors.fetch_add(1, Ordering::Relaxed);
            }
            Err(_) => {
                sch.errors.fetch_add(1, Ordering::Relaxed);
                conn = None;
            }
        }
        k += sch.connections;
    }
    sch.latencies.lock().await.extend(mine);
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((p / 100.0) * sorted.len() as f64) as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn main() {
    let o = options();
    raise_nofile();
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    runtime.block_on(async move {
        let interval = Duration::from_secs_f64(o.interval);
        let give_up = Duration::from_secs_f64(o.seconds + o.header_timeout + 30.0);
        let slow: Vec<_> = (0..o.slow)
            .map(|_| tokio::spawn(slow_client(o.addr.clone(), interval, give_up)))
            .collect();
        // Let the slow connections open and send their first lines.
        tokio::time::sleep(Duration::from_secs(2)).await;
        let cpu0 = client::cpu_seconds();
        let wall0 = Instant::now();
        let count = (o.rate * o.seconds) as usize;
        let start = Instant::now();
        let schedule = Arc::new(Schedule {
            addr: o.addr.clone(),
            connections: o.connections,
            rate: o.rate,
            start,
            count,
            latencies: Mutex::new(Vec::with_capacity(count)),
            errors: AtomicUsize::new(0),
        });
        let normal: Vec<_> = (0..o.connections)
            .map(|w| tokio::spawn(normal_connection(schedule.clone(), w)))
            .collect();
        for t in normal {
            let _ = t.await;
        }
        let took = start.elapsed().as_secs_f64();
        let cpu = client::cpu_seconds() - cpu0;
        let wall = wall0.elapsed().as_secs_f64();
        let mut closed = Vec::new();
        let mut open_failed = 0;
        for t in slow {
            match t.await {
                Ok(Some(after)) => closed.push(after),
                _ => open_failed += 1,
            }
        }
        closed.sort_by(f64::total_cmp);
        let mut ms: Vec<f64> = schedule
            .latencies
            .lock()
            .await
            .iter()
            .map(|s| s * 1e3)
            .collect();
        ms.sort_by(f64::total_cmp);
        println!(
            "normal requests: {} of {count} answered 200 in {took:.1} s ({:.0}/s), errors {}",
            ms.len(),
            ms.len() as f64 / took,
            schedule.errors.load(Ordering::Relaxed)
        );
        println!(
            "latency ms: p50 {:.2}  p99 {:.2}  p99.9 {:.2}  max {:.2}",
            percentile(&ms, 50.0),
            percentile(&ms, 99.0),
            percentile(&ms, 99.9),
            ms.last().copied().unwrap_or(f64::NAN)
        );
        println!(
            "slow connections: {} asked, {} closed by the server, {open_failed} not opened or \
             not closed; closed after p50 {:.2} s, max {:.2} s (header timeout {} s)",
            o.slow,
            closed.len(),
            percentile(&closed, 50.0),
            closed.last().copied().unwrap_or(f64::NAN),
            o.header_timeout
        );
        println!(
            "client CPU during the load: {:.1} % of one core",
            100.0 * cpu / wall.max(1e-9)
        );
    });
}
