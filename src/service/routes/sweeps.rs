//! The sweep API: a sweep (base scene + axes, explicit scenes, interaction
//! map) is one queued row, run whole by one worker through
//! [`crate::study::run`], so identical sub-solves across its points are
//! solved once. Workers take jobs first and sweeps when no job is queued.
//!
//! Point states for the aggregate status: points done are `succeeded`, the
//! point being solved is `running`, the rest are `queued` (or `cancelled` /
//! `failed` with the sweep).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use axum::body::Bytes;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sqlx::{Row, SqlitePool};
use tokio::sync::watch;
use utoipa::{IntoParams, ToSchema};

use crate::observer::{Flow, Progress};
use crate::service::db::now;
use crate::service::error::{ApiError, ErrorBody};
use crate::service::{AppState, Shared};
use crate::study::{StudyObserver, StudyProgress};

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/v1/sweeps", post(submit).get(list))
        .route("/v1/sweeps/{id}", get(status).delete(delete))
        .route("/v1/sweeps/{id}/results", get(results))
        .route("/v1/sweeps/{id}/cancel", post(cancel))
}

/// How many are in each state: a sweep's points, or (`/v1/status`) the
/// jobs or sweeps of the service.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
pub struct PointCounts {
    pub queued: i64,
    pub running: i64,
    pub succeeded: i64,
    pub failed: i64,
    pub cancelled: i64,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct SweepLinks {
    #[serde(rename = "self")]
    pub self_: String,
    pub results: String,
    pub results_csv: String,
    pub cancel: String,
    /// The plots (`/v1/sweeps/{id}/pictures`).
    pub pictures: String,
    /// Server-sent events of the sweep's changes until it ends.
    pub events: String,
}

/// Sub-solve counts so far.
#[derive(Debug, Clone, Default, Serialize, Deserialize, ToSchema)]
pub struct SweepCache {
    pub solves_requested: usize,
    pub solves_done: usize,
    pub cache_hits: usize,
    pub exact_hits: usize,
    pub translated_hits: usize,
}

/// A sweep as clients see it.
#[derive(Debug, Serialize, ToSchema)]
pub struct SweepJob {
    pub id: String,
    /// `queued`, `running`, `succeeded`, `failed`, `cancelled`.
    pub status: String,
    pub spec_hash: String,
    pub code_version: String,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    /// Scene points plus map networks.
    pub points: i64,
    pub points_done: i64,
    /// `points_done / points`, 0..1.
    pub progress: f64,
    pub counts: PointCounts,
    pub cache: SweepCache,
    pub error: Option<String>,
    pub cancel_requested: bool,
    pub attempts: i64,
    /// The sweep whose result this one serves: the same sweep spec, run by
    /// the same build, so the same rows, timings included. Absent when it
    /// ran itself; submit with `?reuse=false` to have it run.
    pub reused_from: Option<String>,
    /// While queued: the queued jobs and earlier queued sweeps that workers
    /// take before this one (every queued job goes before any sweep), so 0
    /// is next. Null once it runs.
    pub queued_ahead: Option<i64>,
    pub links: SweepLinks,
}

struct SweepRow {
    id: String,
    spec: String,
    spec_hash: String,
    status: String,
    points: i64,
    points_done: i64,
    progress: Option<String>,
    cancel_requested: bool,
    attempts: i64,
    created_at: String,
    started_at: Option<String>,
    finished_at: Option<String>,
    error: Option<String>,
    code_version: String,
    reused_from: Option<String>,
    queued_ahead: Option<i64>,
}

/// Read from `sweeps` unaliased (as `db`'s job columns are).
const COLUMNS: &str = "id, spec, spec_hash, status, points, points_done, progress, \
    cancel_requested, attempts, created_at, started_at, finished_at, error, code_version, \
    reused_from, CASE WHEN status = 'queued' THEN \
      (SELECT COUNT(*) FROM jobs q WHERE q.status = 'queued') \
      + (SELECT COUNT(*) FROM sweeps q WHERE q.status = 'queued' AND q.seq < sweeps.seq) \
    END AS queued_ahead";

fn from_row(r: &sqlx::sqlite::SqliteRow) -> Result<SweepRow, sqlx::Error> {
    Ok(SweepRow {
        id: r.try_get("id")?,
        spec: r.try_get("spec")?,
        spec_hash: r.try_get("spec_hash")?,
        status: r.try_get("status")?,
        points: r.try_get("points")?,
        points_done: r.try_get("points_done")?,
        progress: r.try_get("progress")?,
        cancel_requested: r.try_get::<i64, _>("cancel_requested")? != 0,
        attempts: r.try_get("attempts")?,
        created_at: r.try_get("created_at")?,
        started_at: r.try_get("started_at")?,
        finished_at: r.try_get("finished_at")?,
        error: r.try_get("error")?,
        code_version: r.try_get("code_version")?,
        reused_from: r.try_get("reused_from")?,
        queued_ahead: r.try_get("queued_ahead")?,
    })
}

impl From<SweepRow> for SweepJob {
    fn from(r: SweepRow) -> SweepJob {
        let base = format!("/v1/sweeps/{}", r.id);
        let rest = r.points - r.points_done;
        let mut counts = PointCounts {
            succeeded: r.points_done,
            ..Default::default()
        };
        let progress = r
            .progress
            .as_deref()
            .and_then(|p| serde_json::from_str::<Value>(p).ok());
        match r.status.as_str() {
            "running" if rest > 0 => {
                // Several points may run at once (`sweep_threads`).
                let running = progress
                    .as_ref()
                    .and_then(|p| p["points_running"].as_i64())
                    .unwrap_or(1);
                counts.running = running.clamp(1, rest);
                counts.queued = rest - counts.running;
            }
            "queued" | "running" => counts.queued = rest,
            "failed" => counts.failed = rest,
            _ => counts.cancelled = rest,
        }
        let cache = progress
            .and_then(|v| serde_json::from_value(v["cache"].clone()).ok())
            .unwrap_or_default();
        SweepJob {
            links: SweepLinks {
                results: format!("{base}/results"),
                results_csv: format!("{base}/results?format=csv"),
                cancel: format!("{base}/cancel"),
                pictures: format!("{base}/pictures"),
                events: format!("{base}/events"),
                self_: base,
            },
            progress: if r.points > 0 {
                r.points_done as f64 / r.points as f64
            } else {
                1.0
            },
            counts,
            cache,
            id: r.id,
            status: r.status,
            spec_hash: r.spec_hash,
            code_version: r.code_version,
            created_at: r.created_at,
            started_at: r.started_at,
            finished_at: r.finished_at,
            points: r.points,
            points_done: r.points_done,
            error: r.error,
            cancel_requested: r.cancel_requested,
            attempts: r.attempts,
            reused_from: r.reused_from,
            queued_ahead: r.queued_ahead,
        }
    }
}

pub(crate) fn not_found(id: &str) -> ApiError {
    ApiError::NotFound(format!("no sweep with id {id}"))
}

pub(crate) fn sweep_id(raw: &str) -> Result<String, ApiError> {
    uuid::Uuid::parse_str(raw)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| not_found(raw))
}

async fn get_row(pool: &SqlitePool, id: &str) -> Result<Option<SweepRow>, sqlx::Error> {
    let sql = format!("SELECT {COLUMNS} FROM sweeps WHERE id = ?");
    let row = sqlx::query(&sql).bind(id).fetch_optional(pool).await?;
    row.as_ref().map(from_row).transpose()
}

/// A sweep as clients see it, if it exists (`id` checked).
pub(crate) async fn current(pool: &SqlitePool, id: &str) -> Result<Option<SweepJob>, sqlx::Error> {
    Ok(get_row(pool, id).await?.map(SweepJob::from))
}

async fn load(st: &AppState, raw: &str) -> Result<SweepRow, ApiError> {
    let id = sweep_id(raw)?;
    get_row(&st.pool, &id).await?.ok_or_else(|| not_found(raw))
}

/// A sweep's result: its own, or a reused sweep's source's.
const RESULT: &str = "COALESCE(result, \
    (SELECT s.result FROM sweeps s WHERE s.id = sweeps.reused_from))";

/// Serves sweep `id`, if it is still in state `from` and allows reuse, from
/// the newest sweep run (not itself served so) from the same spec by the
/// same build, as `db::reuse` does for jobs: it becomes `succeeded`, all
/// its points done, with the source's progress (its cache counts).
/// Returns the source's id. A read looks first, so a new sweep takes no
/// write lock.
async fn reuse(
    pool: &SqlitePool,
    id: &str,
    made_by: &str,
    from: &str,
) -> Result<Option<String>, sqlx::Error> {
    const SOURCE: &str =
        "SELECT s.id AS source, s.points_done AS done, s.progress AS made FROM sweeps j \
           JOIN sweeps s ON s.spec_hash = j.spec_hash AND s.spec = j.spec \
         WHERE j.id = ?1 AND s.id != j.id AND s.status = 'succeeded' \
           AND s.reused_from IS NULL AND s.made_by = ?2 \
         ORDER BY s.seq DESC LIMIT 1";
    if !crate::service::db::has_source(pool, SOURCE, id, made_by).await? {
        return Ok(None);
    }
    sqlx::query_scalar(&format!(
        "UPDATE sweeps SET status = 'succeeded', reused_from = src.source, \
             points_done = src.done, progress = src.made, \
             started_at = COALESCE(sweeps.started_at, ?4), finished_at = ?4 \
         FROM ({SOURCE}) AS src \
         WHERE sweeps.id = ?1 AND sweeps.status = ?3 AND sweeps.reuse = 1 \
         RETURNING reused_from"
    ))
    .bind(id)
    .bind(made_by)
    .bind(from)
    .bind(now())
    .fetch_optional(pool)
    .await
}

/// A sweep's stored spec and result (for its pictures).
pub struct StoredSweep {
    pub id: String,
    pub status: String,
    pub spec: String,
    /// Present once succeeded (or cancelled, with the partial result).
    pub result: Option<String>,
}

/// The stored spec and result of a sweep (404 when unknown).
pub async fn stored(pool: &SqlitePool, raw: &str) -> Result<StoredSweep, ApiError> {
    let id = sweep_id(raw)?;
    let row = sqlx::query(&format!(
        "SELECT id, status, spec, {RESULT} AS result FROM sweeps WHERE id = ?"
    ))
    .bind(&id)
    .fetch_optional(pool)
    .await?
    .ok_or_else(|| not_found(raw))?;
    Ok(StoredSweep {
        id: row.try_get("id")?,
        status: row.try_get("status")?,
        spec: row.try_get("spec")?,
        result: row.try_get("result")?,
    })
}

/// Sweeps, newest first.
#[derive(Debug, Serialize, ToSchema)]
pub struct SweepList {
    pub items: Vec<SweepJob>,
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct SweepListQuery {
    /// At most this many (1 to 200, default 50).
    pub limit: Option<i64>,
}

#[utoipa::path(get, path = "/v1/sweeps", tag = "sweeps", operation_id = "list_sweeps",
    params(SweepListQuery),
    responses(
        (status = 200, description = "The newest sweeps, newest first", body = SweepList),
    ))]
pub async fn list(
    State(st): State<AppState>,
    Query(q): Query<SweepListQuery>,
) -> Result<Json<SweepList>, ApiError> {
    let limit = q.limit.unwrap_or(50).clamp(1, 200);
    let sql = format!("SELECT {COLUMNS} FROM sweeps ORDER BY seq DESC LIMIT ?");
    let rows = sqlx::query(&sql).bind(limit).fetch_all(&st.pool).await?;
    let items = rows
        .iter()
        .map(|r| from_row(r).map(SweepJob::from))
        .collect::<Result<_, _>>()?;
    Ok(Json(SweepList { items }))
}

#[derive(ToSchema)]
#[schema(example = json!({"base": {"network": {"size": 16}, "dipoles": [{"center": 136}]},
    "axes": {"seed": [1, 2], "d_x": [4, 6]}}))]
#[allow(dead_code)] // documentation only; parsing is `study::from_value`
pub struct SweepSpecDoc {
    #[schema(value_type = Option<Object>)]
    base: Value,
    #[schema(value_type = Option<Object>)]
    axes: Value,
    #[schema(value_type = Option<Vec<Object>>)]
    scenes: Value,
    #[schema(value_type = Option<Vec<String>>)]
    observables: Value,
    #[schema(value_type = Option<bool>)]
    shared_network: Value,
    #[schema(value_type = Option<Object>)]
    map: Value,
}

#[utoipa::path(post, path = "/v1/sweeps", tag = "sweeps", params(super::jobs::SubmitQuery),
    request_body(content = SweepSpecDoc, content_type = "application/json"),
    responses(
        (status = 202, description = "Accepted and queued", body = SweepJob,
            headers(("Location" = String, description = "URL of the sweep"))),
        (status = 400, description = "Not JSON", body = ErrorBody),
        (status = 415, description = "Not `application/json`", body = ErrorBody),
        (status = 422, description = "Invalid sweep; `error.field` names the field (`axes.p[2]`, `base.network.size`)", body = ErrorBody),
    ))]
pub async fn submit(
    State(st): State<AppState>,
    q: Result<Query<super::jobs::SubmitQuery>, axum::extract::rejection::QueryRejection>,
    headers: HeaderMap,
    body: Bytes,
) -> Result<Response, ApiError> {
    let reuse_asked = super::jobs::reuse_param(q)?;
    let ct = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    if ct != "application/json" && !ct.ends_with("+json") {
        return Err(ApiError::UnsupportedMediaType(
            "expected `Content-Type: application/json`".into(),
        ));
    }
    let text = std::str::from_utf8(&body)
        .map_err(|_| ApiError::Malformed("malformed JSON: body is not UTF-8".into()))?;
    let sweep = crate::study::parse(text)?;
    let points = (sweep.points.len() + sweep.map_groups.len()) as i64;
    let value: Value = serde_json::from_str(text).expect("parsed above");
    let canonical = value.to_string();
    let hash = {
        use sha2::Digest;
        let d = sha2::Sha256::digest(canonical.as_bytes());
        d.iter().map(|b| format!("{b:02x}")).collect::<String>()
    };
    let id = uuid::Uuid::now_v7().hyphenated().to_string();
    let sql = format!(
        "INSERT INTO sweeps (id, spec, spec_hash, status, points, created_at, code_version, reuse) \
         VALUES (?, ?, ?, 'queued', ?, ?, ?, ?) RETURNING {COLUMNS}"
    );
    let row = sqlx::query(&sql)
        .bind(&id)
        .bind(&canonical)
        .bind(&hash)
        .bind(points)
        .bind(now())
        .bind(crate::VERSION)
        .bind(reuse_asked)
        .fetch_one(&st.pool)
        .await?;
    let row = from_row(&row)?;
    tracing::info!(sweep = %id, points, "sweep queued");
    st.changed();
    match st.reuse_key().filter(|_| reuse_asked).map(str::to_owned) {
        Some(key) => {
            let (pool, sweep) = (st.pool.clone(), id.clone());
            crate::service::serve_or_wake(&st, "sweep", id.clone(), async move {
                reuse(&pool, &sweep, &key, "queued").await
            });
        }
        None => st.notify.notify_one(),
    }
    Ok((
        StatusCode::ACCEPTED,
        [(header::LOCATION, format!("/v1/sweeps/{id}"))],
        Json(SweepJob::from(row)),
    )
        .into_response())
}

#[utoipa::path(get, path = "/v1/sweeps/{id}", tag = "sweeps",
    params(("id" = String, Path, description = "Sweep id (uuid)")),
    responses(
        (status = 200, description = "Aggregate status", body = SweepJob),
        (status = 404, description = "No such sweep", body = ErrorBody),
    ))]
pub async fn status(
    State(st): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<SweepJob>, ApiError> {
    Ok(Json(load(&st, &id).await?.into()))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ResultsQuery {
    /// `json` (default) or `csv` (the rows).
    pub format: Option<String>,
    /// With `format=csv`: `rows` (default) or `ensembles`.
    pub table: Option<String>,
}

#[utoipa::path(get, path = "/v1/sweeps/{id}/results", tag = "sweeps",
    params(("id" = String, Path, description = "Sweep id (uuid)"), ResultsQuery),
    responses(
        (status = 200, description = "Sweep result (rows, ensembles, cache counts, maps); partial (`complete: false`) when cancelled", body = Object),
        (status = 404, description = "No such sweep", body = ErrorBody),
        (status = 409, description = "Not finished (yet)", body = ErrorBody),
        (status = 422, description = "Bad format", body = ErrorBody),
    ))]
pub async fn results(
    State(st): State<AppState>,
    Path(raw): Path<String>,
    Query(q): Query<ResultsQuery>,
) -> Result<Response, ApiError> {
    let csv = match q.format.as_deref() {
        None | Some("json") => false,
        Some("csv") => true,
        Some(f) => {
            return Err(ApiError::Invalid {
                field: Some("format".into()),
                message: format!("must be json or csv, got `{f}`"),
            })
        }
    };
    let row = load(&st, &raw).await?;
    let text: Option<String> =
        sqlx::query_scalar(&format!("SELECT {RESULT} FROM sweeps WHERE id = ?"))
            .bind(&row.id)
            .fetch_one(&st.pool)
            .await?;
    let Some(text) = text else {
        return Err(ApiError::Conflict(format!(
            "sweep {} is {} and has no results",
            row.id, row.status
        )));
    };
    if !csv {
        return Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response());
    }
    let result: Value =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("stored sweep result: {e}"))?;
    let body = match q.table.as_deref() {
        None | Some("rows") => crate::study::rows_csv(&result),
        Some("ensembles") => crate::study::ensembles_csv_of(&result),
        Some(t) => {
            return Err(ApiError::Invalid {
                field: Some("table".into()),
                message: format!("must be rows or ensembles, got `{t}`"),
            })
        }
    };
    Ok(([(header::CONTENT_TYPE, "text/csv; charset=utf-8")], body).into_response())
}

/// Delete a finished sweep (succeeded, failed or cancelled) with its
/// result. Sweeps served from it (`reused_from`) keep theirs: the first of
/// them is handed the result (`heir`) and serves the others. A queued or
/// running sweep must be cancelled first.
#[utoipa::path(delete, path = "/v1/sweeps/{id}", tag = "sweeps",
    params(("id" = String, Path, description = "Sweep id (uuid)")),
    responses(
        (status = 200, description = "Deleted", body = super::Deletion),
        (status = 404, description = "No such sweep", body = ErrorBody),
        (status = 409, description = "Queued or running: cancel it first", body = ErrorBody),
    ))]
pub async fn delete(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<super::Deletion>, ApiError> {
    let id = sweep_id(&raw)?;
    let d = crate::service::db::delete_sweep(&st.pool, &id).await?;
    st.changed();
    super::deletion("sweep", id, d).map(Json)
}

#[utoipa::path(post, path = "/v1/sweeps/{id}/cancel", tag = "sweeps",
    params(("id" = String, Path, description = "Sweep id (uuid)")),
    responses(
        (status = 200, description = "Cancelled", body = SweepJob),
        (status = 202, description = "Running; it stops within an iteration", body = SweepJob),
        (status = 404, description = "No such sweep", body = ErrorBody),
        (status = 409, description = "Already succeeded or failed", body = ErrorBody),
    ))]
pub async fn cancel(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Response, ApiError> {
    let id = sweep_id(&raw)?;
    let sql = format!(
        "UPDATE sweeps SET status = 'cancelled', cancel_requested = 1, finished_at = ? \
         WHERE id = ? AND status = 'queued' RETURNING {COLUMNS}"
    );
    if let Some(r) = sqlx::query(&sql)
        .bind(now())
        .bind(&id)
        .fetch_optional(&st.pool)
        .await?
    {
        st.changed();
        return Ok((StatusCode::OK, Json(SweepJob::from(from_row(&r)?))).into_response());
    }
    let sql = format!(
        "UPDATE sweeps SET cancel_requested = 1 WHERE id = ? AND status = 'running' RETURNING {COLUMNS}"
    );
    if let Some(r) = sqlx::query(&sql).bind(&id).fetch_optional(&st.pool).await? {
        if let Some(flag) = st.running.lock().expect("running map").get(&id) {
            flag.store(true, Ordering::Relaxed);
        }
        st.changed();
        return Ok((StatusCode::ACCEPTED, Json(SweepJob::from(from_row(&r)?))).into_response());
    }
    let row = load(&st, &raw).await?;
    match row.status.as_str() {
        "cancelled" => Ok((StatusCode::OK, Json(SweepJob::from(row))).into_response()),
        s => Err(ApiError::Conflict(format!("sweep {id} has already {s}"))),
    }
}

/// Start-up recovery: sweeps left `running` go back to the queue (they
/// restart from the first point), unless their cancel was asked for.
pub async fn recover(pool: &SqlitePool) -> Result<(), sqlx::Error> {
    sqlx::query(
        "UPDATE sweeps SET status = 'cancelled', finished_at = ? \
         WHERE status = 'running' AND cancel_requested = 1",
    )
    .bind(now())
    .execute(pool)
    .await?;
    sqlx::query(
        "UPDATE sweeps SET status = 'queued', started_at = NULL, points_done = 0, progress = NULL \
         WHERE status = 'running'",
    )
    .execute(pool)
    .await?;
    Ok(())
}

struct SweepObserver {
    cancel: Arc<AtomicBool>,
    abort: Arc<AtomicBool>,
    tx: watch::Sender<Option<StudyProgress>>,
    stop: Option<&'static str>,
}

impl StudyObserver for SweepObserver {
    fn solve_progress(&mut self, _: &Progress) -> Flow {
        if self.cancel.load(Ordering::Relaxed) {
            self.stop.get_or_insert("cancelled");
            Flow::Stop
        } else if self.abort.load(Ordering::Relaxed) {
            self.stop.get_or_insert("shutdown");
            Flow::Stop
        } else {
            Flow::Continue
        }
    }
    fn point_done(&mut self, p: &StudyProgress) {
        self.tx.send_replace(Some(*p));
    }
    fn point_started(&mut self, p: &StudyProgress) {
        self.tx.send_replace(Some(*p));
    }
}

/// Claims the oldest queued sweep and runs it to the end. Returns whether
/// there was one (the worker loop calls this when no job is queued).
pub async fn run_next(st: &Arc<Shared>) -> bool {
    // As for jobs (`db::claim_next`): with reuse on, a twin of a running
    // sweep waits for it, and its success serves the twin.
    let sql = format!(
        "UPDATE sweeps SET status = 'running', started_at = ?1, attempts = attempts + 1, \
         points_done = 0, progress = NULL \
         WHERE seq = (SELECT q.seq FROM sweeps q WHERE q.status = 'queued' \
                        AND NOT (?2 AND q.reuse = 1 AND EXISTS (SELECT 1 FROM sweeps t \
                          WHERE t.status = 'running' AND t.spec_hash = q.spec_hash AND t.spec = q.spec)) \
                      ORDER BY q.seq LIMIT 1) \
           AND status = 'queued' RETURNING {COLUMNS}"
    );
    let row = match sqlx::query(&sql)
        .bind(now())
        .bind(st.reuse_key().is_some())
        .fetch_optional(&st.pool)
        .await
    {
        Ok(Some(r)) => match from_row(&r) {
            Ok(r) => r,
            Err(e) => {
                tracing::error!(error = %e, "cannot read a claimed sweep");
                return false;
            }
        },
        Ok(None) => return false,
        Err(e) => {
            tracing::error!(error = %e, "cannot claim a sweep");
            return false;
        }
    };
    let id = row.id.clone();
    st.changed();
    if let Some(key) = st.reuse_key() {
        match reuse(&st.pool, &id, key, "running").await {
            Ok(Some(from)) => {
                tracing::info!(sweep = %id, from = %from, "sweep served from an earlier run");
                st.changed();
                return true;
            }
            Ok(None) => {}
            Err(e) => tracing::warn!(sweep = %id, error = %e, "cannot look for an earlier run"),
        }
    }
    let cancel = Arc::new(AtomicBool::new(row.cancel_requested));
    st.running
        .lock()
        .expect("running map")
        .insert(id.clone(), cancel.clone());
    let cancelled_in_db: bool =
        sqlx::query_scalar::<_, i64>("SELECT cancel_requested FROM sweeps WHERE id = ?")
            .bind(&id)
            .fetch_one(&st.pool)
            .await
            .map(|v| v != 0)
            .unwrap_or(false);
    if cancelled_in_db {
        cancel.store(true, Ordering::Relaxed);
    }
    tracing::info!(sweep = %id, "sweep started");
    let end = execute(st, row, cancel).await;
    st.running.lock().expect("running map").remove(&id);
    st.changed();
    match end {
        Ok(status) => tracing::info!(sweep = %id, status, "sweep ended"),
        Err(e) => tracing::error!(sweep = %id, error = %e, "cannot record the end of a sweep"),
    }
    true
}

async fn execute(
    st: &Arc<Shared>,
    row: SweepRow,
    cancel: Arc<AtomicBool>,
) -> Result<&'static str, sqlx::Error> {
    let pool = st.pool.clone();
    let id = row.id.clone();
    let sweep = match crate::study::parse(&row.spec) {
        Ok(s) => s,
        Err(e) => {
            finish(
                &pool,
                &id,
                "failed",
                Some(&format!("stored spec no longer valid: {e}")),
                None,
                None,
            )
            .await?;
            return Ok("failed");
        }
    };
    let (tx, mut rx) = watch::channel::<Option<StudyProgress>>(None);
    let wst = st.clone();
    let wid = id.clone();
    let writer = tokio::spawn(async move {
        while rx.changed().await.is_ok() {
            let p = *rx.borrow_and_update();
            if let Some(p) = p {
                let text = serde_json::to_string(&p).expect("progress serialises");
                let r = sqlx::query(
                    "UPDATE sweeps SET points_done = ?, progress = ? WHERE id = ? AND status = 'running'",
                )
                .bind(p.points_done as i64)
                .bind(text)
                .bind(&wid)
                .execute(&wst.pool)
                .await;
                match r {
                    Ok(_) => wst.progressed(),
                    Err(e) => {
                        tracing::warn!(sweep = %wid, error = %e, "cannot persist sweep progress")
                    }
                }
            }
        }
    });
    let obs = SweepObserver {
        cancel: cancel.clone(),
        abort: st.abort.clone(),
        tx,
        stop: None,
    };
    let threads = sweep_threads(st.config.workers, crate::pair::cores());
    let joined = tokio::task::spawn_blocking(move || {
        let mut obs = obs;
        let out = crate::study::run_with(&sweep, &mut obs, threads);
        (crate::study::to_json(&out), obs.stop, out.complete)
    })
    .await;
    let _ = writer.await;
    let (text, stop, complete) = match joined {
        Ok(v) => v,
        Err(_) => {
            finish(
                &pool,
                &id,
                "failed",
                Some("internal error: the study panicked"),
                None,
                None,
            )
            .await?;
            return Ok("failed");
        }
    };
    if cancel.load(Ordering::Relaxed) || stop == Some("cancelled") {
        finish(&pool, &id, "cancelled", None, Some(&text), None).await?;
        return Ok("cancelled");
    }
    if stop == Some("shutdown") || !complete {
        sqlx::query(
            "UPDATE sweeps SET status = 'queued', started_at = NULL, points_done = 0, progress = NULL \
             WHERE id = ? AND status = 'running'",
        )
        .bind(&id)
        .execute(&pool)
        .await?;
        return Ok("queued");
    }
    let made_by = st.config.build.as_deref();
    finish(&pool, &id, "succeeded", None, Some(&text), made_by).await?;
    if st.reuse_key().is_some() {
        let served = sqlx::query(
            "UPDATE sweeps SET status = 'succeeded', reused_from = ?1, started_at = ?2, finished_at = ?2, \
                 points_done = (SELECT points_done FROM sweeps WHERE id = ?1), \
                 progress = (SELECT progress FROM sweeps WHERE id = ?1) \
             WHERE status = 'queued' AND reuse = 1 AND id != ?1 \
               AND spec_hash = (SELECT spec_hash FROM sweeps WHERE id = ?1) \
               AND spec = (SELECT spec FROM sweeps WHERE id = ?1)",
        )
        .bind(&id)
        .bind(now())
        .execute(&pool)
        .await?
        .rows_affected();
        if served > 0 {
            tracing::info!(sweep = %id, served, "queued twins served from this run");
        }
    }
    Ok("succeeded")
}

/// Points a sweep runs at once: one per worker while the other workers are
/// idle ([`crate::study::run_with`] yields them to jobs), so the service
/// keeps to the cores its `--workers` allow; but two on a two-core host
/// even with one worker, since one job's solve uses both cores there too
/// (`pair`), and never more than the cores.
pub fn sweep_threads(workers: usize, cores: usize) -> usize {
    workers.max(2).min(cores).max(1)
}

async fn finish(
    pool: &SqlitePool,
    id: &str,
    status: &str,
    error: Option<&str>,
    result: Option<&str>,
    made_by: Option<&str>,
) -> Result<(), sqlx::Error> {
    let done: Option<i64> = result
        .and_then(|t| serde_json::from_str::<Value>(t).ok())
        .map(|v| {
            v["rows"].as_array().map_or(0, |a| a.len()) as i64
                + v["maps"].as_array().map_or(0, |a| a.len()) as i64
        });
    sqlx::query(
        "UPDATE sweeps SET status = ?, finished_at = ?, error = ?, result = ?, made_by = ?, \
         points_done = COALESCE(?, points_done) WHERE id = ? AND status = 'running'",
    )
    .bind(status)
    .bind(now())
    .bind(error)
    .bind(result)
    .bind(made_by)
    .bind(done)
    .bind(id)
    .execute(pool)
    .await?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::sweep_threads;

    #[test]
    fn a_sweep_takes_a_thread_per_worker_within_the_cores() {
        // (workers, cores) -> points at once
        for (w, c, t) in [
            (1, 1, 1),
            (1, 2, 2),
            (2, 2, 2),
            (4, 2, 2),
            (8, 32, 8),
            (32, 32, 32),
            (64, 16, 16),
            (1, 16, 2),
        ] {
            assert_eq!(sweep_threads(w, c), t, "{w} workers, {c} cores");
        }
    }
}
