//! The worker pool: `n` tasks, each claiming one run at a time and simulating it off the
//! async runtime, so the async workers (HTTP) never run a simulation.
//!
//! Simulations run on one rayon pool of a thread per core at nice
//! [`SIMULATION_NICE`]: a scan's speeds use every core when the service is otherwise
//! idle (as `tdsteer table1` does), yet the runtime's threads, at the normal priority,
//! get a core as soon as a request arrives: the scheduler gives a nice-0 thread about 10×
//! the share of a nice-10 one, so requests are served promptly while a batch saturates
//! the machine.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

use tokio::sync::Notify;
use tokio::task::JoinHandle;

use super::queue::{ClaimedRun, JobQueue};
use super::runner;

/// How long an idle worker sleeps before looking at the queue again when nobody woke it
/// (another process may have queued work).
const IDLE_POLL: Duration = Duration::from_millis(250);
/// Back-off after a database failure: doubled after each failure in a row, up to
/// [`MAX_BACKOFF`], and back to this after a success.
const ERROR_BACKOFF: Duration = Duration::from_millis(250);
/// Longest back-off between two claims while the database fails.
const MAX_BACKOFF: Duration = Duration::from_secs(8);
/// Tries to store a run's outcome before leaving it to the requeue at the next start.
const STORE_ATTEMPTS: u32 = 5;

/// Nice value of the simulation threads (0 is normal, 19 the lowest priority).
pub const SIMULATION_NICE: i32 = 10;

/// Lower the calling thread's scheduling priority to [`SIMULATION_NICE`]. On Linux the
/// nice value is per thread, and `setpriority(PRIO_PROCESS, 0, ..)` applies to the
/// calling thread only. Elsewhere, or on failure, the thread keeps its priority.
fn lower_priority() {
    #[cfg(target_os = "linux")]
    {
        // SAFETY: setpriority takes plain integers and only changes the calling thread's
        // scheduling attribute; it touches no memory of ours.
        let rc = unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, SIMULATION_NICE) };
        if rc != 0 {
            tracing::debug!("cannot lower the priority of a simulation thread");
        }
    }
}

/// Threads of the simulation pool when set before its first use (0: one per core).
static SIMULATION_THREADS: AtomicUsize = AtomicUsize::new(0);

/// Size the simulation pool (`tdsteer worker --threads N`); effective only before the pool's
/// first use.
pub fn set_simulation_threads(n: usize) {
    SIMULATION_THREADS.store(n, Ordering::Relaxed);
}

/// The simulation pool (built on first use): one thread per core unless
/// [`set_simulation_threads`] said otherwise, low priority.
pub fn simulation_pool() -> &'static rayon::ThreadPool {
    static POOL: OnceLock<rayon::ThreadPool> = OnceLock::new();
    POOL.get_or_init(|| {
        let threads = match SIMULATION_THREADS.load(Ordering::Relaxed) {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        };
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("tdsteer-sim-{i}"))
            .start_handler(|_| lower_priority())
            .build()
            // Building fails only if the OS refuses to spawn threads at start.
            .expect("the simulation thread pool starts")
    })
}

/// Start `n` workers on the current runtime (none for 0).
pub fn spawn_workers(queue: Arc<dyn JobQueue>, wake: Arc<Notify>, n: usize) -> Vec<JoinHandle<()>> {
    (0..n)
        .map(|i| tokio::spawn(worker(i, queue.clone(), wake.clone())))
        .collect()
}

async fn worker(id: usize, queue: Arc<dyn JobQueue>, wake: Arc<Notify>) {
    let mut backoff = ERROR_BACKOFF;
    // The claim a completion handed over (`JobQueue::complete_and_claim`), run without
    // asking the queue again.
    let mut next: Option<ClaimedRun> = None;
    loop {
        let claim = match next.take() {
            Some(claim) => claim,
            None => {
                // Registered before the claim, so a submission between the claim and the
                // wait still wakes this worker.
                let woken = wake.notified();
                match queue.claim_next().await {
                    Ok(Some(claim)) => {
                        backoff = ERROR_BACKOFF;
                        claim
                    }
                    Ok(None) => {
                        backoff = ERROR_BACKOFF;
                        let _ = tokio::time::timeout(IDLE_POLL, woken).await;
                        continue;
                    }
                    Err(error) => {
                        tracing::warn!(worker = id, %error, ?backoff, "claiming a run failed; backing off");
                        tokio::time::sleep(backoff).await;
                        backoff = (backoff * 2).min(MAX_BACKOFF);
                        continue;
                    }
                }
            }
        };
        next = execute(id, queue.as_ref(), claim).await;
    }
}

/// Wait for the simulation, renewing the claim's lease every heartbeat when the queue has
/// leases; `None` when a heartbeat said to drop the run (claim void or job cancelled).
async fn run_with_heartbeat<T>(
    id: usize,
    queue: &dyn JobQueue,
    claim: &ClaimedRun,
    simulation: JoinHandle<T>,
) -> Option<Result<T, tokio::task::JoinError>> {
    let Some(period) = queue.heartbeat_interval() else {
        return Some(simulation.await);
    };
    tokio::pin!(simulation);
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The first tick completes at once; the claim itself set the lease.
    ticker.tick().await;
    loop {
        tokio::select! {
            outcome = &mut simulation => return Some(outcome),
            _ = ticker.tick() => match queue.heartbeat(claim).await {
                Ok(true) => {}
                Ok(false) => {
                    // The simulation thread finishes on its own; its result is dropped.
                    tracing::info!(
                        worker = id,
                        job = %claim.job_id,
                        run = claim.index,
                        "run dropped: its job was cancelled or its lease lost"
                    );
                    return None;
                }
                // The lease is kept while the run goes on; if the database stays away past
                // the lease, the completion is refused and another worker runs it again.
                Err(error) => tracing::warn!(worker = id, %error, "a heartbeat failed"),
            },
        }
    }
}

/// Run `claim` and store its outcome; the worker's next claim when the completion made one.
async fn execute(id: usize, queue: &dyn JobQueue, claim: ClaimedRun) -> Option<ClaimedRun> {
    use crate::service::metrics::{RUNS_FINISHED, RUNS_RUNNING};
    use std::sync::atomic::Ordering;
    RUNS_RUNNING.fetch_add(1, Ordering::Relaxed);
    let next = execute_claim(id, queue, claim).await;
    RUNS_RUNNING.fetch_sub(1, Ordering::Relaxed);
    RUNS_FINISHED.fetch_add(1, Ordering::Relaxed);
    next
}

async fn execute_claim(id: usize, queue: &dyn JobQueue, claim: ClaimedRun) -> Option<ClaimedRun> {
    let work = claim.work.clone();
    // The blocking thread only waits; the run (and a scan's parallel speeds) executes on
    // the low-priority simulation pool.
    let simulation =
        tokio::task::spawn_blocking(move || simulation_pool().install(|| runner::execute(&work)));
    // No outcome: the run was dropped (its claim lost or its job cancelled); nothing to
    // store and no next claim.
    let outcome = run_with_heartbeat(id, queue, &claim, simulation).await?;
    // A failed store (database busy or briefly gone) is retried: the transaction either
    // committed or did not, and a replay of a committed one is refused by the claim check.
    // (A committed completion whose answer was lost also made a claim, which nobody runs:
    // that run waits for its lease to expire, as a killed worker's would.)
    let result = match outcome {
        Ok(Ok(output)) => Ok(output),
        Ok(Err(message)) => Err(message),
        // A panic in the model: the run fails, the worker goes on.
        Err(join) if join.is_panic() => Err("the simulation panicked".to_owned()),
        Err(join) => Err(format!("the simulation task failed: {join}")),
    };
    let mut attempt = 0;
    let stored = loop {
        let stored = match &result {
            Ok(output) => queue.complete_and_claim(&claim, output.clone()).await,
            Err(message) => queue
                .fail_run(&claim, message)
                .await
                .map(|held| (held, None)),
        };
        attempt += 1;
        match stored {
            Err(error) if attempt < STORE_ATTEMPTS => {
                tracing::warn!(worker = id, %error, attempt, "storing a run failed; retrying");
                tokio::time::sleep(ERROR_BACKOFF * 2u32.pow(attempt)).await;
            }
            other => break other,
        }
    };
    match stored {
        Ok((true, next)) => next,
        Ok((false, next)) => {
            tracing::info!(
                worker = id,
                job = %claim.job_id,
                run = claim.index,
                "claim void (job cancelled, deleted or run requeued); result dropped"
            );
            next
        }
        // The run stays `running`: requeued at the next start (SQLite) or claimable again
        // once its lease expires (PostgreSQL).
        Err(error) => {
            tracing::error!(
                worker = id,
                job = %claim.job_id,
                run = claim.index,
                %error,
                "storing a run failed"
            );
            None
        }
    }
}
