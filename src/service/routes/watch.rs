//! Watching a job without polling it: `GET /v1/jobs/{id}/wait` (long-poll:
//! the job once its status changes) and `GET /v1/jobs/{id}/events`
//! (server-sent events: the job each time it changes, until it ends).
//!
//! Both wake on `Shared::job_changes` (claims, ends, cancels, submissions,
//! deletions: anything that moves a job or its place in the queue) and,
//! for a running job's stream, `Shared::job_progress`; they re-read the
//! job only then, or every `poll_interval` in case another process wrote
//! the database.

use std::convert::Infallible;
use std::time::{Duration, Instant};

use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, State};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::Stream;
use serde::Deserialize;
use tokio::sync::watch;
use utoipa::IntoParams;

use crate::service::db::{self, JobRow};
use crate::service::error::{ApiError, ErrorBody};
use crate::service::routes::jobs::{invalid, job_id, Job, JobStatus};
use crate::service::AppState;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs/{id}/wait", get(wait))
        .route("/v1/jobs/{id}/events", get(events))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct WaitQuery {
    /// Seconds to wait at most, 0 to 600 (default 20); never longer than
    /// 2 s short of the request timeout.
    pub timeout: Option<f64>,
}

/// The wait asked for, checked (NaN or a negative number is refused, not
/// clamped).
fn wait_limit(q: Result<Query<WaitQuery>, QueryRejection>) -> Result<Duration, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let t = q.timeout.unwrap_or(20.0);
    if !(0.0..=600.0).contains(&t) {
        return Err(invalid(
            "timeout",
            "must be a number of seconds from 0 to 600",
        ));
    }
    Ok(Duration::from_secs_f64(t))
}

fn ended(s: JobStatus) -> bool {
    !matches!(s, JobStatus::Queued | JobStatus::Running)
}

/// Long-poll a job: the answer comes as soon as its status differs from
/// the one it had when the request arrived, or it has ended, or `timeout`
/// seconds pass (then it is the job as it is).
#[utoipa::path(get, path = "/v1/jobs/{id}/wait", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)"), WaitQuery),
    responses(
        (status = 200, description = "The job, changed or not", body = Job),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 422, description = "`timeout` out of range", body = ErrorBody),
    ))]
pub async fn wait(
    State(st): State<AppState>,
    Path(raw): Path<String>,
    q: Result<Query<WaitQuery>, QueryRejection>,
) -> Result<Json<Job>, ApiError> {
    let limit = wait_limit(q)?;
    let id = job_id(&raw)?;
    let cap = st
        .config
        .request_timeout
        .saturating_sub(Duration::from_secs(2))
        .max(Duration::from_millis(100));
    let deadline = tokio::time::Instant::now() + limit.min(cap);
    // Subscribed before the first read: a change after it wakes the loop.
    let mut changes = st.job_changes.subscribe();
    let mut first: Option<String> = None;
    loop {
        changes.borrow_and_update();
        let job = db::get_job(&st.pool, &id)
            .await?
            .ok_or_else(|| ApiError::job_not_found(&raw))?;
        let changed = first.as_deref().is_some_and(|s| s != job.status);
        let done = !matches!(job.status.as_str(), "queued" | "running");
        if done || changed || tokio::time::Instant::now() >= deadline {
            return Ok(Json(job.into()));
        }
        first.get_or_insert_with(|| job.status.clone());
        tokio::select! {
            _ = changes.changed() => {}
            _ = tokio::time::sleep(st.config.poll_interval) => {}
            _ = tokio::time::sleep_until(deadline) => {}
        }
    }
}

/// Stream a job's changes as server-sent events: an event `job` (data:
/// the job, as `GET /v1/jobs/{id}` answers) at once and again each time
/// it changes (a worker takes it, its progress, its place in the queue, a
/// cancel, its end). The stream ends after the event of a finished job,
/// after an event `deleted` if the job is deleted, after `unavailable` if
/// it cannot be read (the database failed), or when the service
/// shuts down (an `EventSource` then reconnects and gets the job as it
/// is). Comments keep an idle stream open through proxies.
#[utoipa::path(get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "`text/event-stream` of `job` events, each a job as JSON; `deleted` (data `{\"id\"}`) if it is deleted, `unavailable` (an error document) if the job cannot be read",
            content_type = "text/event-stream", body = String),
        (status = 404, description = "No such job", body = ErrorBody),
    ))]
pub async fn events(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let id = job_id(&raw)?;
    let changes = st.job_changes.subscribe();
    let progress = st.job_progress.subscribe();
    let stopping = st.stopping.subscribe();
    // A 404 now, rather than a stream that ends at once.
    let first = db::get_job(&st.pool, &id)
        .await?
        .ok_or_else(|| ApiError::job_not_found(&raw))?;
    let w = Watcher {
        st,
        id,
        first: Some(first),
        last: None,
        done: false,
        changes,
        progress,
        stopping,
    };
    let stream = futures_util::stream::unfold(w, |mut w| async move {
        let event = w.next().await?;
        Some((Ok(event), w))
    });
    Ok(Sse::new(stream).keep_alive(KeepAlive::default()))
}

/// One event stream's state.
struct Watcher {
    st: AppState,
    id: String,
    /// The row read before the stream began, sent first.
    first: Option<JobRow>,
    /// The last job sent, as JSON: an event goes out only when it differs.
    last: Option<String>,
    done: bool,
    changes: watch::Receiver<u64>,
    progress: watch::Receiver<u64>,
    stopping: watch::Receiver<bool>,
}

impl Watcher {
    /// The next event, or None when the stream ends.
    async fn next(&mut self) -> Option<Event> {
        let started = Instant::now();
        loop {
            if self.done || *self.stopping.borrow() {
                return None;
            }
            let row = match self.first.take() {
                Some(r) => Ok(Some(r)),
                None => {
                    self.changes.borrow_and_update();
                    self.progress.borrow_and_update();
                    db::get_job(&self.st.pool, &self.id).await
                }
            };
            let job: Job = match row {
                Ok(Some(r)) => r.into(),
                Ok(None) => {
                    self.done = true;
                    let data = serde_json::json!({ "id": self.id }).to_string();
                    return Some(Event::default().event("deleted").data(data));
                }
                Err(e) => {
                    self.done = true;
                    tracing::warn!(job = %self.id, error = %e, "event stream: cannot read the job");
                    // As any 500: the cause goes to the log only.
                    let data = serde_json::json!({"error": {
                        "code": "internal", "message": "internal server error"}});
                    return Some(Event::default().event("unavailable").data(data.to_string()));
                }
            };
            let text = serde_json::to_string(&job).expect("a job serialises");
            if self.last.as_deref() != Some(text.as_str()) {
                self.done = ended(job.status);
                self.last = Some(text.clone());
                tracing::trace!(job = %self.id, status = job.status.as_str(),
                    waited_ms = started.elapsed().as_secs_f64() * 1e3, "job event");
                return Some(Event::default().event("job").data(text));
            }
            // Other jobs' progress cannot change a queued job's answer.
            let running = job.status == JobStatus::Running;
            tokio::select! {
                _ = self.changes.changed() => {}
                _ = self.progress.changed(), if running => {}
                _ = self.stopping.changed() => {}
                _ = tokio::time::sleep(self.st.config.poll_interval) => {}
            }
        }
    }
}
