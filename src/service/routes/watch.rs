//! Watching a job or a sweep without polling it: `GET /v1/jobs/{id}/wait`
//! (long-poll: the job once its status changes) and `GET
//! /v1/jobs/{id}/events`, `GET /v1/sweeps/{id}/events` (server-sent
//! events: the job or sweep each time it changes, until it ends).
//!
//! They wake on `Shared::changes` (claims, ends, cancels, submissions,
//! deletions: anything that moves a job or a sweep or its place in the
//! queue) and, while what they follow runs, `Shared::progress`; they
//! re-read it only then, or every `poll_interval` in case another process
//! wrote the database.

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

use crate::service::db;
use crate::service::error::{ApiError, ErrorBody};
use crate::service::routes::jobs::{invalid, job_id, Job};
use crate::service::routes::sweeps::{self, SweepJob};
use crate::service::AppState;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs/{id}/wait", get(wait))
        .route("/v1/jobs/{id}/events", get(job_events))
        .route("/v1/sweeps/{id}/events", get(sweep_events))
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

/// A job or sweep in this state will not change again.
fn ended(status: &str) -> bool {
    !matches!(status, "queued" | "running")
}

/// Long-poll a job: the answer comes as soon as its status differs from
/// the one it had when the request arrived, or it has ended, or `timeout`
/// seconds pass or the service begins to stop (then it is the job as it
/// is: the graceful stop waits for open requests).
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
    let mut changes = st.changes.subscribe();
    let mut stopping = st.stopping.subscribe();
    let mut first: Option<String> = None;
    loop {
        changes.borrow_and_update();
        let job = db::get_job(&st.pool, &id)
            .await?
            .ok_or_else(|| ApiError::job_not_found(&raw))?;
        let changed = first.as_deref().is_some_and(|s| s != job.status);
        let over = tokio::time::Instant::now() >= deadline || *stopping.borrow();
        if ended(&job.status) || changed || over {
            return Ok(Json(job.into()));
        }
        first.get_or_insert_with(|| job.status.clone());
        tokio::select! {
            _ = changes.changed() => {}
            _ = stopping.changed() => {}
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
/// it cannot be read (the database failed), or when the service shuts
/// down (an `EventSource` then reconnects and gets the job as it is).
/// Comments keep an idle stream open through proxies.
#[utoipa::path(get, path = "/v1/jobs/{id}/events", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "`text/event-stream` of `job` events, each a job as JSON; `deleted` (data `{\"id\"}`) if it is deleted, `unavailable` (an error document) if the job cannot be read",
            content_type = "text/event-stream", body = String),
        (status = 404, description = "No such job", body = ErrorBody),
    ))]
pub async fn job_events(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let id = job_id(&raw)?;
    stream(st, Kind::Job, id, ApiError::job_not_found(&raw)).await
}

/// Stream a sweep's changes as server-sent events: an event `sweep`
/// (data: the sweep, as `GET /v1/sweeps/{id}` answers) at once and again
/// each time it changes (its place in the queue, each point started or
/// done, a cancel, its end); it ends as a job's stream does.
#[utoipa::path(get, path = "/v1/sweeps/{id}/events", tag = "sweeps",
    params(("id" = String, Path, description = "Sweep id (uuid)")),
    responses(
        (status = 200, description = "`text/event-stream` of `sweep` events, each a sweep as JSON; `deleted` (data `{\"id\"}`) if it is deleted, `unavailable` (an error document) if the sweep cannot be read",
            content_type = "text/event-stream", body = String),
        (status = 404, description = "No such sweep", body = ErrorBody),
    ))]
pub async fn sweep_events(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let id = sweeps::sweep_id(&raw)?;
    stream(st, Kind::Sweep, id, sweeps::not_found(&raw)).await
}

/// What a stream follows.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Job,
    Sweep,
}

/// One read of what a stream follows.
struct Seen {
    /// As its status route answers.
    json: String,
    running: bool,
    ended: bool,
}

impl Kind {
    fn event(self) -> &'static str {
        match self {
            Kind::Job => "job",
            Kind::Sweep => "sweep",
        }
    }

    async fn read(self, st: &AppState, id: &str) -> Result<Option<Seen>, sqlx::Error> {
        let seen = |json: String, status: &str| Seen {
            json,
            running: status == "running",
            ended: ended(status),
        };
        Ok(match self {
            Kind::Job => db::get_job(&st.pool, id).await?.map(|r| {
                let job = Job::from(r);
                let status = job.status.as_str();
                seen(
                    serde_json::to_string(&job).expect("a job serialises"),
                    status,
                )
            }),
            Kind::Sweep => sweeps::current(&st.pool, id).await?.map(|s: SweepJob| {
                let json = serde_json::to_string(&s).expect("a sweep serialises");
                seen(json, &s.status)
            }),
        })
    }
}

async fn stream(
    st: AppState,
    kind: Kind,
    id: String,
    not_found: ApiError,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    // Subscribed before the first read: a change after it wakes the stream.
    let changes = st.changes.subscribe();
    let progress = st.progress.subscribe();
    let stopping = st.stopping.subscribe();
    // A 404 now, rather than a stream that ends at once.
    let first = kind.read(&st, &id).await?.ok_or(not_found)?;
    let w = Watcher {
        st,
        kind,
        id,
        first: Some(first),
        last: None,
        running: false,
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
    kind: Kind,
    id: String,
    /// The read made before the stream began, sent first.
    first: Option<Seen>,
    /// The last JSON sent: an event goes out only when it differs.
    last: Option<String>,
    /// The last read was of it running (its progress then matters).
    running: bool,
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
            let read = match self.first.take() {
                Some(seen) => Ok(Some(seen)),
                None => {
                    // Progress elsewhere cannot change what a queued one says.
                    tokio::select! {
                        _ = self.changes.changed() => {}
                        _ = self.progress.changed(), if self.running => {}
                        _ = self.stopping.changed() => {}
                        _ = tokio::time::sleep(self.st.config.poll_interval) => {}
                    }
                    if *self.stopping.borrow() {
                        return None;
                    }
                    self.changes.borrow_and_update();
                    self.progress.borrow_and_update();
                    self.kind.read(&self.st, &self.id).await
                }
            };
            let seen = match read {
                Ok(Some(seen)) => seen,
                Ok(None) => {
                    self.done = true;
                    let data = serde_json::json!({ "id": self.id }).to_string();
                    return Some(Event::default().event("deleted").data(data));
                }
                Err(e) => {
                    self.done = true;
                    tracing::warn!(id = %self.id, error = %e, "event stream: cannot read");
                    // As any 500: the cause goes to the log only.
                    let data = serde_json::json!({"error": {
                        "code": "internal", "message": "internal server error"}});
                    return Some(Event::default().event("unavailable").data(data.to_string()));
                }
            };
            self.running = seen.running;
            if self.last.as_deref() != Some(seen.json.as_str()) {
                self.done = seen.ended;
                tracing::trace!(id = %self.id, kind = self.kind.event(),
                    waited_ms = started.elapsed().as_secs_f64() * 1e3, "event");
                let event = Event::default().event(self.kind.event()).data(&seen.json);
                self.last = Some(seen.json);
                return Some(event);
            }
        }
    }
}
