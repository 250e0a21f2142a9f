//! The worker pool: takes queued jobs (fair share among submitters, FIFO
//! for each; once the next one's memory fits), runs the core on the
//! blocking pool, persists progress (throttled) and the outcome.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::sync::watch;

use crate::observer::{Flow, Observer, Progress};

use super::db::{self, JobRow};
use super::documents;
use super::Shared;

/// Why the observer asked the core to stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopReason {
    Cancelled,
    TimeLimit,
    /// Server shutdown after the grace period: the job goes back to the queue.
    Shutdown,
}

/// Lives on the blocking thread with the solve; every call is a few atomic
/// loads and one clock read, the database is written from the async side.
struct JobObserver {
    cancel: Arc<AtomicBool>,
    abort: Arc<AtomicBool>,
    deadline: Instant,
    interval: Duration,
    last_sent: Option<Instant>,
    latest: Progress,
    tx: watch::Sender<Option<Progress>>,
    stop: Option<StopReason>,
}

impl Observer for JobObserver {
    fn progress(&mut self, p: &Progress) -> Flow {
        self.latest = *p;
        let now = Instant::now();
        if self
            .last_sent
            .is_none_or(|t| now.duration_since(t) >= self.interval)
        {
            self.last_sent = Some(now);
            self.tx.send_replace(Some(*p));
        }
        let reason = if self.cancel.load(Ordering::Relaxed) {
            Some(StopReason::Cancelled)
        } else if now >= self.deadline {
            Some(StopReason::TimeLimit)
        } else if self.abort.load(Ordering::Relaxed) {
            Some(StopReason::Shutdown)
        } else {
            None
        };
        match reason {
            Some(r) => {
                self.stop.get_or_insert(r);
                Flow::Stop
            }
            None => Flow::Continue,
        }
    }
}

/// Documents computed on the blocking thread (serialising a large strain
/// field is real work).
struct Done {
    result: String,
    strains: String,
    clusters: String,
    stop: Option<StopReason>,
    latest: Progress,
    spec: crate::spec::SceneSpec,
}

/// Bytes of [`Shared::reserved`] held for one job, given back on drop.
struct Held<'a> {
    reserved: &'a AtomicU64,
    bytes: u64,
}

impl Held<'_> {
    /// Holds `bytes` instead (the job claimed may not be the one peeked).
    fn resize(&mut self, bytes: u64) {
        self.reserved.fetch_add(bytes, Ordering::SeqCst);
        self.reserved.fetch_sub(self.bytes, Ordering::SeqCst);
        self.bytes = bytes;
    }
}

impl Drop for Held<'_> {
    fn drop(&mut self) {
        self.reserved.fetch_sub(self.bytes, Ordering::SeqCst);
    }
}

fn estimate(spec: &str) -> u64 {
    crate::spec::parse(spec).map_or(0, |s| crate::scene::memory_estimate(&s))
}

/// Reserves the memory of the job a claim would take now, if it fits
/// beside the jobs running: their estimates and its own within
/// `--memory-mb`, or within the memory available (which already holds
/// what they have allocated, so this counts them twice: big scenes run
/// fewer at once than would fit, never more). A job always fits when
/// nothing else is reserved, so one too big for the machine still runs,
/// alone. None: wait for a job to end.
async fn reserve(st: &Shared) -> Option<Held<'_>> {
    let need = match db::next_spec(&st.pool, st.reuse_key().is_some()).await {
        Ok(spec) => spec.as_deref().map_or(0, estimate),
        Err(_) => 0,
    };
    loop {
        let held = st.reserved.load(Ordering::SeqCst);
        if held > 0 && st.memory_budget().is_some_and(|b| held + need > b) {
            return None;
        }
        if st
            .reserved
            .compare_exchange(held, held + need, Ordering::SeqCst, Ordering::SeqCst)
            .is_ok()
        {
            return Some(Held {
                reserved: &st.reserved,
                bytes: need,
            });
        }
    }
}

/// One worker: claim, run, repeat; sleep on the queue's `Notify` (or the
/// fallback poll) when there is nothing to do or the next job does not fit
/// in memory beside the running ones; leave when shutdown starts.
pub async fn worker_loop(index: usize, st: Arc<Shared>, mut shutdown: watch::Receiver<bool>) {
    tracing::debug!(worker = index, "worker started");
    loop {
        if *shutdown.borrow() {
            break;
        }
        let Some(mut held) = reserve(&st).await else {
            tracing::debug!(worker = index, "the next job waits for memory");
            tokio::select! {
                _ = st.notify.notified() => {}
                _ = tokio::time::sleep(st.config.poll_interval) => {}
                r = shutdown.changed() => if r.is_err() { break },
            }
            continue;
        };
        match db::claim_next(&st.pool, st.reuse_key().is_some()).await {
            Ok(Some(job)) => {
                st.changed();
                held.resize(estimate(&job.spec));
                run_job(&st, job).await;
                st.changed();
                drop(held);
                // A worker waiting for memory may start the next job now.
                st.notify.notify_one();
            }
            Ok(None) => {
                drop(held);
                // No job queued: run a sweep, if one is (jobs go first).
                if super::routes::sweeps::run_next(&st).await {
                    continue;
                }
                tokio::select! {
                    _ = st.notify.notified() => {}
                    _ = tokio::time::sleep(st.config.poll_interval) => {}
                    r = shutdown.changed() => if r.is_err() { break },
                }
            }
            Err(e) => {
                drop(held);
                tracing::error!(worker = index, error = %e, "cannot claim a job");
                tokio::select! {
                    _ = tokio::time::sleep(st.config.poll_interval) => {}
                    r = shutdown.changed() => if r.is_err() { break },
                }
            }
        }
    }
    tracing::debug!(worker = index, "worker stopped");
}

async fn run_job(st: &Arc<Shared>, job: JobRow) {
    let id = job.id.clone();
    let span = tracing::info_span!("job", id = %id);
    // Submission tries this first; a job queued before a crash or restart,
    // or claimed before that try, is served here.
    if let Some(key) = st.reuse_key() {
        match db::reuse(&st.pool, &id, key, "running").await {
            Ok(Some(row)) => {
                tracing::info!(parent: &span, from = ?row.reused_from, "job served from an earlier solve");
                return;
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(parent: &span, error = %e, "cannot look for an earlier solve"),
        }
    }
    let cancel = Arc::new(AtomicBool::new(false));
    st.running
        .lock()
        .expect("running map")
        .insert(id.clone(), cancel.clone());
    // A cancel that arrived between the claim and the insert above is only
    // in the database; see `routes::jobs::cancel` for the other half.
    if db::cancel_requested(&st.pool, &id).await.unwrap_or(false) {
        cancel.store(true, Ordering::Relaxed);
    }
    tracing::info!(parent: &span, attempt = job.attempts, "job started");

    let outcome = execute(st, &job, cancel.clone()).await;
    let end = finish(st, &id, outcome, cancel.load(Ordering::Relaxed)).await;
    st.running.lock().expect("running map").remove(&id);
    match end {
        Ok(status) => tracing::info!(parent: &span, status, "job ended"),
        // Left `running` in the database: start-up recovery requeues it.
        Err(e) => tracing::error!(parent: &span, error = %e, "cannot record the end of a job"),
    }
}

enum Outcome {
    Done(Box<Done>),
    Failed(String),
}

async fn execute(st: &Arc<Shared>, job: &JobRow, cancel: Arc<AtomicBool>) -> Outcome {
    let spec = match crate::spec::parse(&job.spec) {
        Ok(s) => s,
        // Only possible if validation got stricter since the job was accepted.
        Err(e) => return Outcome::Failed(format!("stored spec no longer valid: {e}")),
    };
    let (tx, rx) = watch::channel(None);
    let writer = tokio::spawn(progress_writer(st.clone(), job.id.clone(), rx));
    let obs = JobObserver {
        cancel,
        abort: st.abort.clone(),
        deadline: Instant::now() + st.config.job_time_limit,
        interval: st.config.progress_interval,
        last_sent: None,
        latest: Progress::default(),
        tx,
        stop: None,
    };
    let joined = tokio::task::spawn_blocking(move || {
        let _busy = crate::pair::Busy::enter();
        let mut obs = obs;
        let out = crate::scene::run(&spec, &mut obs);
        Done {
            result: crate::scene::to_json(&out.result),
            strains: documents::strains_json(&out),
            clusters: documents::clusters_json(&spec, &out),
            stop: obs.stop,
            latest: obs.latest,
            spec,
        }
    })
    .await;
    // The sender went with the observer, so the writer ends after its last write.
    let _ = writer.await;
    match joined {
        Ok(done) => Outcome::Done(Box::new(done)),
        Err(e) if e.is_panic() => Outcome::Failed("internal error: the solver panicked".into()),
        Err(e) => Outcome::Failed(format!("internal error: {e}")),
    }
}

async fn progress_writer(st: Arc<Shared>, id: String, mut rx: watch::Receiver<Option<Progress>>) {
    while rx.changed().await.is_ok() {
        let p = *rx.borrow_and_update();
        if let Some(p) = p {
            let text = serde_json::to_string(&p).expect("progress serialises");
            match db::set_progress(&st.pool, &id, &text).await {
                Ok(()) => st.progressed(),
                Err(e) => tracing::warn!(job = %id, error = %e, "cannot persist progress"),
            }
        }
    }
}

/// Records how a job ended; returns the new status.
async fn finish(
    st: &Arc<Shared>,
    id: &str,
    outcome: Outcome,
    cancel_flag: bool,
) -> Result<&'static str, sqlx::Error> {
    let pool = &st.pool;
    let done = match outcome {
        Outcome::Failed(msg) => {
            db::finish_other(pool, id, "failed", Some(&msg)).await?;
            return Ok("failed");
        }
        Outcome::Done(d) => d,
    };
    // A cancel asked for while the job was running wins even if the solve
    // got to the end first: the client was told it would be cancelled.
    if cancel_flag || done.stop == Some(StopReason::Cancelled) {
        db::finish_other(pool, id, "cancelled", None).await?;
        return Ok("cancelled");
    }
    match done.stop {
        Some(StopReason::TimeLimit) => {
            db::finish_other(pool, id, "failed", Some("time limit exceeded")).await?;
            Ok("failed")
        }
        Some(StopReason::Shutdown) => {
            db::requeue(pool, id).await?;
            Ok("queued")
        }
        Some(StopReason::Cancelled) => unreachable!("handled above"),
        None => {
            let interaction = documents::interaction_row(id, &done.spec, &done.result);
            let progress = serde_json::to_string(&done.latest).ok();
            let served = db::finish_succeeded(
                pool,
                id,
                &done.result,
                &done.strains,
                &done.clusters,
                progress.as_deref(),
                interaction.as_ref(),
                st.config.build.as_deref(),
                st.reuse_key().is_some(),
            )
            .await?;
            if served > 0 {
                tracing::info!(job = %id, served, "queued twins served from this solve");
            }
            Ok("succeeded")
        }
    }
}
