//! Retention by count holds its bound as the writer goes (issue 16, item 4): after every
//! acknowledged write the table holds at most the bound plus one batch, and a database
//! that was over the bound is pruned when the service starts, before any request.

use std::time::Duration;

use tdsteer::service::AppState;
use tdsteer::service::config::{Config, Retention};
use tdsteer::service::store::evaluations::{NewEvaluation, compress, now_ms};

use crate::common::{TestApp, empty_snapshot};

async fn count(state: &AppState) -> i64 {
    sqlx::query_scalar("SELECT count(*) FROM evaluations")
        .fetch_one(state.store.sqlite().expect("the SQLite store").pool())
        .await
        .expect("a count")
}

/// (lowest, highest) sequence number stored.
async fn seq_range(state: &AppState) -> (i64, i64) {
    sqlx::query_as("SELECT min(seq), max(seq) FROM evaluations")
        .fetch_one(state.store.sqlite().expect("the SQLite store").pool())
        .await
        .expect("a range")
}

/// Eight clients post 600 evaluations as fast as they are answered with a bound of 50.
/// A batch holds at most one row per client in flight, so after each client's
/// acknowledged write the table holds at most 50 + 8 rows; the interval pass (every 50 ms
/// in these tests) cannot keep that bound at this rate.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_count_never_exceeds_the_bound_and_a_batch_after_an_acknowledged_write() {
    const KEEP: u64 = 50;
    const CLIENTS: usize = 8;
    const PER_CLIENT: usize = 75;
    let app = TestApp::builder()
        .retention(Retention::MaxCount(KEEP))
        .spawn()
        .await;
    let app = std::sync::Arc::new(app);
    let clients = (0..CLIENTS).map(|_| {
        let app = std::sync::Arc::clone(&app);
        tokio::spawn(async move {
            let mut most = 0;
            for _ in 0..PER_CLIENT {
                let response = app.evaluate(&empty_snapshot()).await;
                assert_eq!(response.status(), reqwest::StatusCode::OK);
                let stored = count(&app.state).await;
                most = most.max(stored);
                assert!(
                    stored <= (KEEP as usize + CLIENTS) as i64,
                    "{stored} evaluations stored after an acknowledged write; the bound is \
                     {KEEP} and a batch at most {CLIENTS}"
                );
            }
            most
        })
    });
    let mut most = 0;
    for client in futures::future::join_all(clients).await {
        most = most.max(client.expect("the client ends"));
    }
    assert!(most >= KEEP as i64, "the bound was never reached: {most}");
    // The last batch's pruning follows its acknowledgement: the newest KEEP remain, with
    // consecutive sequence numbers (the oldest went first).
    let mut stored = count(&app.state).await;
    for _ in 0..100 {
        if stored == KEEP as i64 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
        stored = count(&app.state).await;
    }
    assert_eq!(stored, KEEP as i64);
    let (low, high) = seq_range(&app.state).await;
    assert_eq!(high - low + 1, KEEP as i64);
    assert_eq!(high, (CLIENTS * PER_CLIENT) as i64);
}

/// 300 evaluations stored without retention; the service restarted on the same file with
/// a bound of 100 and a retention interval of an hour holds the newest 100 when its start
/// returns, and keeps the bound on the next writes.
#[tokio::test]
async fn the_first_pass_at_start_prunes_a_database_over_the_bound() {
    let dir = tempfile::tempdir().expect("a temporary directory");
    let url = format!("sqlite://{}", dir.path().join("over.db").display());
    let first = AppState::start(Config::with_database(url.clone()))
        .await
        .expect("the service starts");
    let rows = (0..300).map(|i| {
        first.store.insert(NewEvaluation {
            id: uuid::Uuid::now_v7(),
            session: Some("over".to_owned()),
            time: Some(f64::from(i)),
            created_at_ms: now_ms(),
            model_version: "test".to_owned(),
            request: compress(b"{}"),
            response: compress(b"{}"),
            original: None,
        })
    });
    for stored in futures::future::join_all(rows).await {
        stored.expect("stored");
    }
    assert_eq!(count(&first).await, 300);

    let mut config = Config::with_database(url);
    config.retain_evaluations = Some(Retention::MaxCount(100));
    config.retention_interval = Duration::from_secs(3600);
    let second = AppState::start(config).await.expect("the service restarts");
    assert_eq!(count(&second).await, 100);
    assert_eq!(seq_range(&second).await, (201, 300));

    for i in 0..20 {
        second
            .store
            .insert(NewEvaluation {
                id: uuid::Uuid::now_v7(),
                session: Some("over".to_owned()),
                time: Some(f64::from(300 + i)),
                created_at_ms: now_ms(),
                model_version: "test".to_owned(),
                request: compress(b"{}"),
                response: compress(b"{}"),
                original: None,
            })
            .await
            .expect("stored");
        // One row a batch: the bound plus that row at most, whatever the interval.
        assert!(count(&second).await <= 101);
    }
}
