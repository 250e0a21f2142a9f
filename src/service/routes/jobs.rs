//! The job API: submit, status, documents, cancel, list.

use axum::body::Bytes;
use axum::extract::{FromRequest, Path, Query, Request, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use chrono::{DateTime, Utc};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

use crate::service::db::{self, Document, JobRow, ListFilter};
use crate::service::error::{ApiError, ErrorBody};
use crate::service::AppState;
use crate::spec::SceneSpec;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/jobs", post(submit).get(list))
        .route("/v1/jobs/{id}", get(status).delete(delete))
        .route("/v1/jobs/{id}/result", get(result))
        .route("/v1/jobs/{id}/strains", get(strains))
        .route("/v1/jobs/{id}/clusters", get(clusters))
        .route("/v1/jobs/{id}/cancel", post(cancel))
}

/// Job states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Cancelled,
}

impl JobStatus {
    pub fn as_str(self) -> &'static str {
        match self {
            JobStatus::Queued => "queued",
            JobStatus::Running => "running",
            JobStatus::Succeeded => "succeeded",
            JobStatus::Failed => "failed",
            JobStatus::Cancelled => "cancelled",
        }
    }

    fn parse(s: &str) -> Option<JobStatus> {
        [
            JobStatus::Queued,
            JobStatus::Running,
            JobStatus::Succeeded,
            JobStatus::Failed,
            JobStatus::Cancelled,
        ]
        .into_iter()
        .find(|v| v.as_str() == s)
    }
}

/// Where a running job is (persisted at most every 250 ms).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct JobProgress {
    /// Solve of the scene, 0-based (an interaction scene has three).
    pub solve: usize,
    pub solves: usize,
    /// Load step, 1-based, of `steps`.
    pub step: usize,
    pub steps: usize,
    /// Iteration within the step.
    pub iteration: usize,
    /// 0; 1 while a solve is made again with the load path's linkages
    /// solved, after the solve without them drew one taut (its steps count
    /// from 1 again).
    #[serde(default)]
    pub attempt: usize,
    /// Max residual force, units of mu r0.
    pub max_force: f64,
    /// Current total energy, when the core reports it.
    #[serde(default)]
    pub energy: Option<f64>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct JobLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub result: String,
    pub strains: String,
    pub clusters: String,
    pub cancel: String,
    /// Server-sent events of the job's changes until it ends.
    pub events: String,
}

/// A job as clients see it.
#[derive(Debug, Serialize, ToSchema)]
pub struct Job {
    /// uuid
    pub id: String,
    pub status: JobStatus,
    /// SHA-256 of the canonical spec.
    pub spec_hash: String,
    /// fibernet version that accepted (and runs) the job.
    pub code_version: String,
    /// RFC 3339, UTC.
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Last persisted progress (running jobs; kept after the end).
    pub progress: Option<JobProgress>,
    /// Why the job failed.
    pub error: Option<String>,
    /// A cancel was asked for (a running job stops within an iteration).
    pub cancel_requested: bool,
    /// How many times a worker started it (more than 1 after a restart; 0
    /// for a job served from an earlier solve at submission).
    pub attempts: i64,
    /// The job whose result, strains and clusters this one serves: the same
    /// canonical spec, solved by the same build (`fibernet.build` of the
    /// result: the sources' hash, compiler, target, profile and CPU
    /// features), so the same numbers, timings included. Absent when the job
    /// was solved itself. Submit with `?reuse=false` to have it solved.
    pub reused_from: Option<String>,
    /// While queued: how many queued jobs workers take before this one, so
    /// 0 is next. Workers take the oldest job of a user with the fewest
    /// jobs running: with one user, first in, first out, and this is exact;
    /// with several, it assumes their jobs are taken in turn. A job whose
    /// twin (the same spec) is running waits for the twin's result instead,
    /// and is passed over meanwhile. Null once it runs.
    pub queued_ahead: Option<i64>,
    /// Who submitted it: the `X-Fibernet-User` header of the submission
    /// (null without one). Workers share themselves out among users (fair
    /// share).
    pub user: Option<String>,
    /// The canonical spec, every default written out.
    #[schema(value_type = Object)]
    pub spec: Value,
    pub links: JobLinks,
}

impl From<JobRow> for Job {
    fn from(r: JobRow) -> Job {
        let base = format!("/v1/jobs/{}", r.id);
        Job {
            links: JobLinks {
                result: format!("{base}/result"),
                strains: format!("{base}/strains"),
                clusters: format!("{base}/clusters"),
                cancel: format!("{base}/cancel"),
                events: format!("{base}/events"),
                self_: base,
            },
            status: JobStatus::parse(&r.status).unwrap_or(JobStatus::Failed),
            progress: r
                .progress
                .as_deref()
                .and_then(|p| serde_json::from_str(p).ok()),
            spec: serde_json::from_str(&r.spec).unwrap_or(Value::Null),
            id: r.id,
            spec_hash: r.spec_hash,
            code_version: r.code_version,
            created_at: r.created_at,
            started_at: r.started_at,
            finished_at: r.finished_at,
            error: r.error,
            cancel_requested: r.cancel_requested,
            attempts: r.attempts,
            reused_from: r.reused_from,
            queued_ahead: r.queued_ahead,
            user: Some(r.submitter).filter(|s| !s.is_empty()),
        }
    }
}

/// A page of jobs, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct JobList {
    pub items: Vec<Job>,
    /// Pass as `cursor` for the next (older) page; absent on the last page.
    pub next_cursor: Option<String>,
}

/// Scene spec (see the README and CONTRACT.md); unknown fields are rejected.
/// Only `network.size` and `dipoles` are required.
#[derive(ToSchema)]
#[schema(example = json!({"network": {"size": 16}, "dipoles": [{"nodes": [136, 140]}]}))]
#[allow(dead_code)] // documentation only; parsing is `spec::parse`
pub struct SceneSpecDoc {
    /// `{size, p, seed, kappa_tilde, mu, dilution, protect_radius, prune_dangling, removed_bonds}`
    #[schema(value_type = Object)]
    network: Value,
    /// `[{nodes: [a, b], force, kind}]` or the placement form `{center, orientation, span}`.
    #[schema(value_type = Vec<Object>)]
    dipoles: Value,
    /// `{steps}`
    #[schema(value_type = Option<Object>)]
    loading: Value,
    /// `{method: newton|cg|fire|linear, force_tol, energy_tol, energy_zero, max_iterations, predictor, check_minimum, order (linear: 1|3)}`
    #[schema(value_type = Option<Object>)]
    solver: Value,
    /// `{strain_threshold, fields, per_step, decay, histogram}`
    #[schema(value_type = Option<Object>)]
    analysis: Value,
    /// Two-dipole interaction analysis (needs exactly two dipoles).
    #[schema(value_type = Option<bool>)]
    interaction: Value,
}

/// The request body of a submission: JSON, validated by the core's
/// `spec::parse` so that the service and `fibernet solve` agree on every
/// error and its field.
pub struct SpecBody(pub SceneSpec);

impl<S: Send + Sync> FromRequest<S> for SpecBody {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        let ct = req
            .headers()
            .get(header::CONTENT_TYPE)
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        let essence = ct
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        if essence != "application/json" && !essence.ends_with("+json") {
            return Err(ApiError::UnsupportedMediaType(
                "expected `Content-Type: application/json`".into(),
            ));
        }
        let bytes = Bytes::from_request(req, state).await.map_err(|e| {
            if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
                ApiError::PayloadTooLarge(e.body_text())
            } else {
                ApiError::BadRequest(e.body_text())
            }
        })?;
        let text = std::str::from_utf8(&bytes)
            .map_err(|_| ApiError::Malformed("malformed JSON: body is not UTF-8".into()))?;
        Ok(SpecBody(crate::spec::parse(text)?))
    }
}

pub(crate) fn job_id(raw: &str) -> Result<String, ApiError> {
    // Only ids we issued exist; anything that is not a uuid is simply unknown.
    uuid::Uuid::parse_str(raw)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| ApiError::job_not_found(raw))
}

async fn load(st: &AppState, raw: &str) -> Result<JobRow, ApiError> {
    let id = job_id(raw)?;
    db::get_job(&st.pool, &id)
        .await?
        .ok_or_else(|| ApiError::job_not_found(raw))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SubmitQuery {
    /// `true` (default): if this build has already solved the same canonical
    /// spec, it is served from that solve (`reused_from`) and succeeds
    /// without being solved. `false`: solve it again.
    pub reuse: Option<String>,
}

/// The `reuse` flag of a submission (jobs and sweeps).
pub fn reuse_param(
    q: Result<Query<SubmitQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<bool, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::BadRequest(e.body_text()))?;
    match q.reuse.as_deref() {
        None | Some("true") => Ok(true),
        Some("false") => Ok(false),
        Some(_) => Err(invalid("reuse", "must be `true` or `false`")),
    }
}

/// Submit a scene. The job is stored before the answer, so a `202` is never
/// lost. A spec this build has already solved is served from that solve
/// right after (see `reuse`): poll as for any job.
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    params(SubmitQuery,
        ("X-Fibernet-User" = Option<String>, Header,
            description = "Who submits: 1 to 64 letters, digits or `. _ - @ +`. Workers take the oldest job of a user with the fewest jobs running (fair share).")),
    request_body(content = SceneSpecDoc, content_type = "application/json"),
    responses(
        (status = 202, description = "Accepted and queued", body = Job,
            headers(("Location" = String, description = "URL of the job"))),
        (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 413, description = "Body too large", body = ErrorBody),
        (status = 415, description = "Not `application/json`", body = ErrorBody),
        (status = 422, description = "Invalid spec; `error.field` names the field", body = ErrorBody),
    ))]
pub async fn submit(
    State(st): State<AppState>,
    q: Result<Query<SubmitQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    SpecBody(spec): SpecBody,
) -> Result<Response, ApiError> {
    let reuse = reuse_param(q)?;
    let user = user_header(&headers)?;
    // v7: time-ordered, so ids sort roughly like submissions.
    let id = uuid::Uuid::now_v7().hyphenated().to_string();
    let row = db::insert_job(
        &st.pool,
        &id,
        &spec.canonical_json(),
        &spec.hash(),
        reuse,
        &user,
    )
    .await?;
    tracing::info!(job = %id, "job queued");
    st.changed();
    match st.reuse_key().filter(|_| reuse).map(str::to_owned) {
        Some(key) => {
            let (pool, job) = (st.pool.clone(), id.clone());
            crate::service::serve_or_wake(&st, "job", id.clone(), async move {
                let row = db::reuse(&pool, &job, &key, "queued").await?;
                Ok(row.and_then(|r| r.reused_from))
            });
        }
        None => st.notify.notify_one(),
    }
    let location = format!("/v1/jobs/{id}");
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, location)],
        Json(Job::from(row)),
    )
        .into_response())
}

/// Status of a job, with progress while it runs and the error when it failed.
#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "The job", body = Job),
        (status = 404, description = "No such job", body = ErrorBody),
    ))]
pub async fn status(
    State(st): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Job>, ApiError> {
    Ok(Json(load(&st, &id).await?.into()))
}

async fn document(st: &AppState, raw: &str, doc: Document) -> Result<Response, ApiError> {
    let job = load(st, raw).await?;
    if job.status != "succeeded" {
        let why = match job.status.as_str() {
            "queued" | "running" => "has not finished yet",
            _ => "did not succeed, so it has no result",
        };
        return Err(ApiError::Conflict(format!(
            "job {} is {} and {why}",
            job.id, job.status
        )));
    }
    let text = db::get_document(&st.pool, &job.id, doc)
        .await?
        .ok_or_else(|| anyhow::anyhow!("succeeded job {} has no stored result", job.id))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}

/// The result document, byte for byte what `fibernet solve` prints for the spec.
#[utoipa::path(get, path = "/v1/jobs/{id}/result", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "Result document (see CONTRACT.md)", body = Object),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 409, description = "Job not succeeded (yet)", body = ErrorBody),
    ))]
pub async fn result(
    State(st): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    document(&st, &id, Document::Result).await
}

/// Per-bond strain `eps = r/r0 - 1` of the final state: `{"bonds": [[a, b], ...], "eps": [...]}`.
/// Large: gzip-compressed when the client sends `Accept-Encoding: gzip`.
#[utoipa::path(get, path = "/v1/jobs/{id}/strains", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "Strain field", body = Object),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 409, description = "Job not succeeded (yet)", body = ErrorBody),
    ))]
pub async fn strains(
    State(st): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    document(&st, &id, Document::Strains).await
}

/// Cluster node sets: `{"strain_threshold", "tensile": [node...], "compressive": [node...]}`.
#[utoipa::path(get, path = "/v1/jobs/{id}/clusters", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "Cluster node sets", body = Object),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 409, description = "Job not succeeded (yet)", body = ErrorBody),
    ))]
pub async fn clusters(
    State(st): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    document(&st, &id, Document::Clusters).await
}

/// Delete a finished job (succeeded, failed or cancelled) with its result,
/// strains, clusters and interaction row. Jobs served from it
/// (`reused_from`) keep their documents: the first of them is handed them
/// (`heir`) and serves the others. A queued or running job must be
/// cancelled first. SQLite reuses the freed pages for later results; the
/// file itself shrinks only by `VACUUM`, with the service stopped.
#[utoipa::path(delete, path = "/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "Deleted", body = super::Deletion),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 409, description = "Queued or running: cancel it first", body = ErrorBody),
    ))]
pub async fn delete(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<super::Deletion>, ApiError> {
    let id = job_id(&raw)?;
    let d = db::delete_job(&st.pool, &id).await?;
    st.changed();
    super::deletion("job", id, d).map(Json)
}

/// Cancel a job: a queued one at once (`200`, `cancelled`); a running one
/// within an iteration (`202`, still `running` with `cancel_requested`; poll
/// until `cancelled`). Cancelling a cancelled job is a no-op.
#[utoipa::path(post, path = "/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "Cancelled", body = Job),
        (status = 202, description = "Running; it will stop", body = Job),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 409, description = "Already succeeded or failed", body = ErrorBody),
    ))]
pub async fn cancel(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    let id = job_id(&raw)?;
    if let Some(row) = db::cancel_queued(&st.pool, &id).await? {
        tracing::info!(job = %id, "queued job cancelled");
        st.changed();
        return Ok((StatusCode::OK, Json(Job::from(row))).into_response());
    }
    // Database first, then the flag: a worker that claimed the job but has
    // not registered its flag yet reads `cancel_requested` after registering.
    if let Some(row) = db::request_cancel_running(&st.pool, &id).await? {
        if let Some(flag) = st.running.lock().expect("running map").get(&id) {
            flag.store(true, std::sync::atomic::Ordering::Relaxed);
        }
        tracing::info!(job = %id, "cancel requested for a running job");
        st.changed();
        return Ok((StatusCode::ACCEPTED, Json(Job::from(row))).into_response());
    }
    let job = load(&st, &raw).await?;
    match job.status.as_str() {
        "cancelled" => Ok((StatusCode::OK, Json(Job::from(job))).into_response()),
        s => Err(ApiError::Conflict(format!("job {id} has already {s}"))),
    }
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListQuery {
    /// Only jobs in this state.
    pub status: Option<String>,
    /// Only jobs created strictly after this instant (RFC 3339).
    pub created_after: Option<String>,
    /// Only jobs created strictly before this instant (RFC 3339).
    pub created_before: Option<String>,
    /// Page size, 1..=500 (default 50).
    pub limit: Option<String>,
    /// `next_cursor` of the previous page.
    pub cursor: Option<String>,
    /// Only jobs of this canonical spec (`spec_hash` of a job or of a
    /// result's `fibernet` object: 64 hex digits).
    pub spec_hash: Option<String>,
    /// Only jobs submitted by this user (`X-Fibernet-User`).
    pub user: Option<String>,
}

/// Who submits (`X-Fibernet-User`, optional): up to 64 letters, digits and
/// `. _ - @ +`; empty when absent.
pub const USER_HEADER: &str = "x-fibernet-user";

fn user_header(headers: &HeaderMap) -> Result<String, ApiError> {
    let Some(v) = headers.get(USER_HEADER) else {
        return Ok(String::new());
    };
    let ok = |s: &str| {
        (1..=64).contains(&s.len())
            && s.bytes()
                .all(|b| b.is_ascii_alphanumeric() || b".-_@+".contains(&b))
    };
    match v.to_str() {
        Ok(s) if ok(s) => Ok(s.to_string()),
        _ => Err(invalid(
            "X-Fibernet-User",
            "must be 1 to 64 letters, digits or . _ - @ +",
        )),
    }
}

pub(crate) fn invalid(field: &str, message: impl Into<String>) -> ApiError {
    ApiError::Invalid {
        field: Some(field.into()),
        message: message.into(),
    }
}

fn instant(field: &str, v: &Option<String>) -> Result<Option<String>, ApiError> {
    v.as_deref()
        .map(|s| {
            DateTime::parse_from_rfc3339(s)
                .map(|t| db::timestamp(t.with_timezone(&Utc)))
                .map_err(|e| invalid(field, format!("not an RFC 3339 instant: {e}")))
        })
        .transpose()
}

/// Jobs, newest first, filtered, in pages linked by `next_cursor`.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs", params(ListQuery),
    responses(
        (status = 200, description = "A page of jobs", body = JobList),
        (status = 422, description = "A bad parameter", body = ErrorBody),
    ))]
pub async fn list(
    State(st): State<AppState>,
    q: Result<Query<ListQuery>, axum::extract::rejection::QueryRejection>,
    _headers: HeaderMap,
) -> Result<Json<JobList>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let status = match q.status.as_deref() {
        None => None,
        Some(s) => Some(
            JobStatus::parse(s)
                .ok_or_else(|| {
                    invalid(
                        "status",
                        "must be one of queued, running, succeeded, failed, cancelled",
                    )
                })?
                .as_str()
                .to_string(),
        ),
    };
    let limit = match q.limit.as_deref() {
        None => 50,
        Some(s) => s
            .parse::<i64>()
            .ok()
            .filter(|n| (1..=500).contains(n))
            .ok_or_else(|| invalid("limit", "must be an integer in [1, 500]"))?,
    };
    let before_seq = match q.cursor.as_deref() {
        None => None,
        Some(s) => Some(
            s.parse::<i64>()
                .ok()
                .filter(|n| *n > 0)
                .ok_or_else(|| invalid("cursor", "not a cursor from `next_cursor`"))?,
        ),
    };
    let spec_hash = match q.spec_hash {
        None => None,
        Some(h) if h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()) => {
            Some(h.to_ascii_lowercase())
        }
        Some(_) => return Err(invalid("spec_hash", "must be 64 hex digits (SHA-256)")),
    };
    let filter = ListFilter {
        status,
        spec_hash,
        submitter: q.user,
        created_after: instant("created_after", &q.created_after)?,
        created_before: instant("created_before", &q.created_before)?,
        before_seq,
        // One extra row tells whether there is a next page.
        limit: limit + 1,
    };
    let mut rows = db::list_jobs(&st.pool, &filter).await?;
    let next_cursor = if rows.len() as i64 > limit {
        rows.truncate(limit as usize);
        rows.last().map(|r| r.seq.to_string())
    } else {
        None
    };
    Ok(Json(JobList {
        items: rows.into_iter().map(Job::from).collect(),
        next_cursor,
    }))
}
