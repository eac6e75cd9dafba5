//! Admission of assessments on the request path (`--max-pending-assessments`): with every
//! permit taken, `POST /v1/snapshots/assess` and the plot are answered 503
//! `assessments-busy` with `Retry-After` at once, and answered normally as soon as a permit
//! is free; an answered request gives its permit back.

use crate::common;

use std::time::Duration;

use common::{TestApp, problem};
use reqwest::StatusCode;
use tdsteer::service::examples::tight_gap_assessment;

#[tokio::test]
async fn an_assessment_over_the_cap_is_503_at_once_and_served_when_a_permit_is_free() {
    let app = TestApp::builder()
        .configure(|c| c.max_pending_assessments = 2)
        .spawn()
        .await;
    let post = || {
        app.client
            .post(app.url("/v1/snapshots/assess"))
            .json(&tight_gap_assessment("table4_driver_1"))
            .send()
    };
    // Answered normally, and the permit comes back with the answer.
    let first = post().await.expect("sent");
    assert_eq!(first.status(), StatusCode::OK);
    let location = first
        .headers()
        .get("location")
        .and_then(|v| v.to_str().ok())
        .expect("stored, with its location")
        .to_owned();
    assert_eq!(app.state.assessments.available_permits(), 2);

    // Every permit held (as two long assessments would): refused at once, not queued.
    let held = app
        .state
        .assessments
        .clone()
        .try_acquire_many_owned(2)
        .expect("both permits free");
    let started = std::time::Instant::now();
    let busy = post().await.expect("sent");
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "refused without waiting for a permit"
    );
    assert_eq!(
        busy.headers()
            .get("retry-after")
            .and_then(|v| v.to_str().ok()),
        Some("1")
    );
    let body = problem(busy, StatusCode::SERVICE_UNAVAILABLE).await;
    assert!(
        body["type"]
            .as_str()
            .is_some_and(|t| t.ends_with("assessments-busy")),
        "{body}"
    );
    assert!(
        body["detail"]
            .as_str()
            .is_some_and(|d| d.contains("--max-pending-assessments")),
        "{body}"
    );
    // The plot predicts again, so it is admitted the same way.
    let plot = app.get(&format!("{location}/plot.svg")).await;
    problem(plot, StatusCode::SERVICE_UNAVAILABLE).await;

    // One permit free again: served.
    drop(held);
    let again = post().await.expect("sent");
    assert_eq!(again.status(), StatusCode::OK);
    let plot = app.get(&format!("{location}/plot.svg")).await;
    assert_eq!(plot.status(), StatusCode::OK);
    assert_eq!(app.state.assessments.available_permits(), 2);
}
