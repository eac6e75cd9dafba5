//! The worker pool: `n` tasks, each claiming one run at a time and simulating it on Tokio's
//! blocking pool, so the async workers (HTTP) never run a simulation.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::Notify;
use tokio::task::JoinHandle;

use super::queue::{ClaimedRun, JobQueue};
use super::runner;

/// How long an idle worker sleeps before looking at the queue again when nobody woke it
/// (another process may have queued work).
const IDLE_POLL: Duration = Duration::from_millis(250);
/// Back-off after a database failure.
const ERROR_BACKOFF: Duration = Duration::from_secs(1);

/// Start `n` workers on the current runtime.
pub fn spawn_workers(queue: Arc<dyn JobQueue>, wake: Arc<Notify>, n: usize) -> Vec<JoinHandle<()>> {
    (0..n.max(1))
        .map(|i| tokio::spawn(worker(i, queue.clone(), wake.clone())))
        .collect()
}

async fn worker(id: usize, queue: Arc<dyn JobQueue>, wake: Arc<Notify>) {
    loop {
        // Registered before the claim, so a submission between the claim and the wait
        // still wakes this worker.
        let woken = wake.notified();
        match queue.claim_next().await {
            Ok(Some(claim)) => execute(id, queue.as_ref(), claim).await,
            Ok(None) => {
                let _ = tokio::time::timeout(IDLE_POLL, woken).await;
            }
            Err(error) => {
                tracing::warn!(worker = id, %error, "claiming a run failed; backing off");
                tokio::time::sleep(ERROR_BACKOFF).await;
            }
        }
    }
}

async fn execute(id: usize, queue: &dyn JobQueue, claim: ClaimedRun) {
    let work = claim.work.clone();
    let outcome = tokio::task::spawn_blocking(move || runner::execute(&work)).await;
    let stored = match outcome {
        Ok(Ok(output)) => queue.complete_run(&claim, output).await,
        Ok(Err(message)) => queue.fail_run(&claim, &message).await,
        // A panic in the model: the run fails, the worker goes on.
        Err(join) => {
            let message = if join.is_panic() {
                "the simulation panicked".to_owned()
            } else {
                format!("the simulation task failed: {join}")
            };
            queue.fail_run(&claim, &message).await
        }
    };
    match stored {
        Ok(true) => {}
        Ok(false) => tracing::info!(
            worker = id,
            job = %claim.job_id,
            run = claim.index,
            "claim void (job cancelled, deleted or run requeued); result dropped"
        ),
        // The run stays `running` and is requeued at the next start.
        Err(error) => tracing::error!(
            worker = id,
            job = %claim.job_id,
            run = claim.index,
            %error,
            "storing a run failed"
        ),
    }
}
