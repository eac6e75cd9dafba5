//! Errors that tell the truth about the database (issue 16, item 6): a file that is not
//! tdsteer's is refused before anything in it changes, an unsupported scheme is named, and
//! a full disk is called "disk full", at start and as the 503 detail while running, with
//! `Retry-After` and without SQLite's own text.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sqlx::ConnectOptions;
use sqlx::sqlite::SqliteConnectOptions;
use tdsteer::service::AppState;
use tdsteer::service::config::Config;

use crate::common::{empty_snapshot, free_port};

/// Another program's SQLite file with an `evaluations` table of its own, in the default
/// rollback-journal mode: `serve` refuses it, and its bytes, journal mode (header bytes 18
/// and 19: 1 for a rollback journal, 2 for WAL) and directory are as they were.
#[tokio::test]
async fn a_foreign_database_is_refused_before_anything_in_it_changes() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let path = dir.path().join("other.db");
    let mut connection = SqliteConnectOptions::new()
        .filename(&path)
        .create_if_missing(true)
        .connect()
        .await
        .expect("a new file");
    for statement in [
        "CREATE TABLE evaluations (who TEXT, score REAL)",
        "INSERT INTO evaluations VALUES ('ann', 3.5)",
    ] {
        sqlx::query(statement)
            .execute(&mut connection)
            .await
            .expect("written");
    }
    drop(connection);
    // Closing happens on sqlx's worker thread: wait until the file is all there is.
    let listing = |dir: &Path| -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .expect("the directory")
            .map(|e| {
                e.expect("an entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        names.sort();
        names
    };
    let deadline = Instant::now() + Duration::from_secs(5);
    while listing(dir.path()) != ["other.db"] && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let before = std::fs::read(&path).expect("the file");
    assert_eq!(
        &before[18..20],
        &[1, 1],
        "a rollback-journal file to start with"
    );

    let url = format!("sqlite://{}", path.display());
    let error = AppState::start(Config::with_database(url))
        .await
        .expect_err("a foreign file is refused");
    let message = format!("{error:#}");
    assert!(
        message.contains("no migration history") && message.contains("evaluations"),
        "{message}"
    );
    assert_eq!(std::fs::read(&path).expect("the file"), before);
    assert_eq!(
        listing(dir.path()),
        ["other.db"],
        "no WAL, no -shm, no journal"
    );
}

/// `tdsteer serve` with `--database url` on `port`, its stderr captured.
fn serve(url: &str, port: u16) -> Child {
    Command::new(env!("CARGO_BIN_EXE_tdsteer"))
        .args([
            "serve",
            "--addr",
            &format!("127.0.0.1:{port}"),
            "--database",
            url,
            "--workers",
            "1",
            // Well inside `exited`'s 30 s: a graceful stop under load must not race it.
            "--shutdown-timeout",
            "5s",
        ])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the binary starts")
}

/// Wait at most 30 s for `child` to exit; its status and stderr. The stderr is read while
/// the child runs: a server that logs more than the pipe holds (64 kB, a warning per
/// failed request on a full disk) would otherwise block on its next write and never exit.
fn exited(mut child: Child) -> (std::process::ExitStatus, String) {
    let reader = child.stderr.take().map(|mut pipe| {
        std::thread::spawn(move || {
            let mut stderr = String::new();
            std::io::Read::read_to_string(&mut pipe, &mut stderr).expect("stderr");
            stderr
        })
    });
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Some(status) = child.try_wait().expect("a status") {
            let stderr = reader
                .map(|r| r.join().expect("the stderr reader"))
                .unwrap_or_default();
            return (status, stderr);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the server did not exit");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn an_unsupported_scheme_is_named_in_the_error() {
    let (status, stderr) = exited(serve("mysql://app:s3cret@db:3306/tdsteer", free_port()));
    assert!(!status.success());
    assert!(
        stderr.contains("unsupported scheme \"mysql\""),
        "the scheme is not named: {stderr}"
    );
    assert!(!stderr.contains("s3cret"), "the password shows: {stderr}");
    assert!(!stderr.contains("unable to open database file"), "{stderr}");
}

/// A tmpfs mounted for one test, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    /// `None` (and one line saying so) where mounting is not permitted.
    fn mount(at: &Path, size: &str) -> Option<Self> {
        let mounted = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !mounted {
            eprintln!("skipped: cannot mount a tmpfs here (needs root or CAP_SYS_ADMIN)");
            return None;
        }
        Some(Self(at.to_owned()))
    }

    /// Write a file until the file system has no space left; its path.
    fn fill(&self) -> PathBuf {
        use std::io::Write;
        let path = self.0.join("filler");
        let mut file = std::fs::File::create(&path).expect("the filler");
        let chunk = vec![0x5au8; 4096];
        while file.write_all(&chunk).is_ok() {}
        path
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// POST one evaluation; (status, Retry-After, body).
async fn post(client: &reqwest::Client, base: &str) -> (u16, Option<String>, serde_json::Value) {
    let response = client
        .post(format!("{base}/v1/snapshots/evaluate"))
        .json(&empty_snapshot())
        .send()
        .await
        .expect("an answer");
    let status = response.status().as_u16();
    let retry = response
        .headers()
        .get("retry-after")
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned);
    (
        status,
        retry,
        response.json().await.unwrap_or(serde_json::Value::Null),
    )
}

async fn ready(client: &reqwest::Client, base: &str, child: &mut Child) {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(r) = client.get(format!("{base}/healthz")).send().await
            && r.status().is_success()
        {
            return;
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!("the server exited: {status}");
        }
        assert!(Instant::now() < deadline, "the server did not come up");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A real full disk (a 6 MB tmpfs filled up): writes answer 503 "disk full" with
/// `Retry-After` and no SQLite text, `/readyz` says the same, writes succeed again once
/// space is freed; the server stopped, the disk filled again, a restart is refused with
/// "disk full" on its error line.
#[tokio::test]
async fn a_full_disk_is_called_disk_full_while_running_and_at_start() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let Some(disk) = Tmpfs::mount(dir.path(), "6m") else {
        return;
    };
    let url = format!("sqlite://{}", dir.path().join("full.db").display());
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let client = reqwest::Client::new();
    let mut child = serve(&url, port);
    ready(&client, &base, &mut child).await;
    assert_eq!(post(&client, &base).await.0, 200);

    let filler = disk.fill();
    let mut refused = None;
    for _ in 0..2000 {
        let (status, retry, body) = post(&client, &base).await;
        if status != 200 {
            refused = Some((status, retry, body));
            break;
        }
    }
    let (status, retry, body) = refused.expect("a write fails on the full disk");
    assert_eq!(status, 503, "{body}");
    assert_eq!(retry.as_deref(), Some("5"));
    let detail = body["detail"].as_str().expect("a detail");
    assert!(detail.contains("disk full"), "{detail}");
    for raw in [
        "code:",
        "error returned from database",
        "database or disk is full",
    ] {
        assert!(!detail.contains(raw), "SQLite's text in {detail}");
    }
    let readyz = client
        .get(format!("{base}/readyz"))
        .send()
        .await
        .expect("an answer");
    assert_eq!(readyz.status().as_u16(), 503);
    let readyz: serde_json::Value = readyz.json().await.expect("a problem");
    assert!(
        readyz["detail"]
            .as_str()
            .is_some_and(|d| d.contains("disk full")),
        "{readyz}"
    );

    std::fs::remove_file(&filler).expect("space freed");
    let deadline = Instant::now() + Duration::from_secs(20);
    while post(&client, &base).await.0 != 200 {
        assert!(Instant::now() < deadline, "writes did not recover");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }

    // A clean stop (the WAL and its index removed), a full disk, a restart.
    // SAFETY: kill(2) on the child's pid, which it still is (not yet reaped).
    let pid = libc::pid_t::try_from(child.id()).expect("a pid");
    assert_eq!(unsafe { libc::kill(pid, libc::SIGTERM) }, 0);
    let (_, stderr) = exited(child);
    assert!(!stderr.contains("panicked"), "{stderr}");
    let names = |dir: &Path| -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .expect("the directory")
            .map(|e| {
                e.expect("an entry")
                    .file_name()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect();
        names.sort();
        names
    };
    assert_eq!(
        names(dir.path()),
        ["full.db"],
        "a clean stop leaves one file"
    );
    let filler = disk.fill();
    refused_on_a_full_disk(&url);

    // Killed, the server leaves its WAL and index (already allocated): still refused.
    std::fs::remove_file(&filler).expect("space freed");
    // A new port: the first may have been taken by another test meanwhile.
    let port = free_port();
    let base = format!("http://127.0.0.1:{port}");
    let mut child = serve(&url, port);
    ready(&client, &base, &mut child).await;
    assert_eq!(post(&client, &base).await.0, 200);
    child.kill().expect("SIGKILL");
    let _ = child.wait();
    assert_eq!(names(dir.path()), ["full.db", "full.db-shm", "full.db-wal"]);
    let _filler = disk.fill();
    refused_on_a_full_disk(&url);
}

/// `serve` on `url` exits unsuccessfully with "disk full" on its error line.
fn refused_on_a_full_disk(url: &str) {
    let (status, stderr) = exited(serve(url, free_port()));
    assert!(!status.success(), "the server started on a full disk");
    let line = stderr
        .lines()
        .find(|l| l.starts_with("error:"))
        .unwrap_or_default();
    assert!(line.contains("disk full"), "{stderr}");
}

/// A PostgreSQL schema that has tables but no migration history is refused, and nothing is
/// created in it; an empty schema, and tdsteer's own on a second start, are accepted.
#[tokio::test]
async fn a_postgres_schema_with_tables_and_no_history_is_refused_unchanged() {
    let Some(pg) = crate::common::postgres::PgServer::start() else {
        return;
    };
    let pool = sqlx::postgres::PgPoolOptions::new()
        .max_connections(1)
        .connect(&pg.url())
        .await
        .expect("connects");
    for statement in [
        "CREATE SCHEMA other",
        "CREATE TABLE other.jobs (who text)",
        "INSERT INTO other.jobs VALUES ('ann')",
        "CREATE SCHEMA empty",
    ] {
        sqlx::query(statement)
            .execute(&pool)
            .await
            .expect("executed");
    }
    let tables = |schema: &'static str| {
        let pool = pool.clone();
        async move {
            sqlx::query_scalar::<_, String>(
                "SELECT table_name::text FROM information_schema.tables \
                 WHERE table_schema = $1 ORDER BY 1",
            )
            .bind(schema)
            .fetch_all(&pool)
            .await
            .expect("listed")
        }
    };
    let error = tdsteer::service::store::postgres::connect(&pg.url(), "other", 2)
        .await
        .expect_err("refused");
    let message = format!("{error:#}");
    assert!(
        message.contains("no migration history") && message.contains("jobs"),
        "{message}"
    );
    assert!(
        !message.contains(crate::common::postgres::PASSWORD),
        "{message}"
    );
    assert_eq!(tables("other").await, ["jobs"]);

    tdsteer::service::store::postgres::connect(&pg.url(), "empty", 2)
        .await
        .expect("an empty schema is taken");
    assert!(
        tables("empty")
            .await
            .contains(&"_sqlx_migrations".to_owned())
    );
    tdsteer::service::store::postgres::connect(&pg.url(), "empty", 2)
        .await
        .expect("tdsteer's own schema again");
}
