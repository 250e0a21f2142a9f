//! Liveness, the service's state, and the API description.

use std::sync::OnceLock;

use axum::extract::State;
use axum::http::header;
use axum::response::IntoResponse;
use axum::routing::get;
use axum::{Json, Router};
use serde::Serialize;
use utoipa::ToSchema;

use super::sweeps::PointCounts;
use crate::service::error::ApiError;
use crate::service::AppState;

pub fn router() -> Router<AppState> {
    Router::new()
        .route("/healthz", get(healthz))
        .route("/v1/status", get(status))
        .route("/openapi.json", get(openapi_json))
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok` when the database answers.
    pub status: String,
    pub version: String,
}

/// Liveness: the process serves and its database answers.
#[utoipa::path(get, path = "/healthz", tag = "meta",
    responses((status = 200, description = "Alive", body = Health)))]
pub async fn healthz(State(st): State<AppState>) -> Result<Json<Health>, ApiError> {
    sqlx::query("SELECT 1").execute(&st.pool).await?;
    Ok(Json(Health {
        status: "ok".into(),
        version: crate::VERSION.into(),
    }))
}

/// One user's jobs waiting or running (`X-Fibernet-User`; null for jobs
/// submitted without one).
#[derive(Debug, Serialize, ToSchema)]
pub struct UserLoad {
    pub user: Option<String>,
    pub queued: i64,
    pub running: i64,
}

/// What the service is and how busy it is.
#[derive(Debug, Serialize, ToSchema)]
pub struct ServiceStatus {
    pub version: String,
    /// The commit the binary was built from (`-dirty` if its sources
    /// differed), if built in a git checkout.
    pub commit: Option<String>,
    /// What fixes its numbers beyond a spec (`fibernet.build` of results).
    pub build: String,
    /// When this process started serving (RFC 3339, UTC).
    pub started_at: String,
    /// Jobs solved at once (`--workers`).
    pub workers: usize,
    /// Points a sweep runs at once while the other workers are idle.
    pub sweep_threads: usize,
    /// CPU cores this process may use.
    pub cores: usize,
    /// Wall-time limit per job, seconds.
    pub job_time_limit_s: f64,
    /// Memory the jobs may take together, MB: `--memory-mb`, or the memory
    /// available now (null where unknown).
    pub memory_budget_mb: Option<f64>,
    /// The memory estimates of the jobs running, MB.
    pub memory_reserved_mb: f64,
    pub jobs: PointCounts,
    pub sweeps: PointCounts,
    /// The users with jobs queued or running, by name (jobs without a user
    /// first): how the workers are shared out (fair share).
    pub users: Vec<UserLoad>,
}

async fn counts(pool: &sqlx::SqlitePool, table: &str) -> Result<PointCounts, sqlx::Error> {
    let sql = format!("SELECT status, COUNT(*) FROM {table} GROUP BY status");
    let rows: Vec<(String, i64)> = sqlx::query_as(&sql).fetch_all(pool).await?;
    let mut c = PointCounts::default();
    for (status, n) in rows {
        match status.as_str() {
            "queued" => c.queued = n,
            "running" => c.running = n,
            "succeeded" => c.succeeded = n,
            "failed" => c.failed = n,
            "cancelled" => c.cancelled = n,
            _ => {}
        }
    }
    Ok(c)
}

async fn users(pool: &sqlx::SqlitePool) -> Result<Vec<UserLoad>, sqlx::Error> {
    let rows: Vec<(String, i64, i64)> = sqlx::query_as(
        "SELECT submitter, SUM(status = 'queued'), SUM(status = 'running') FROM jobs \
         WHERE status IN ('queued', 'running') GROUP BY submitter \
         ORDER BY submitter",
    )
    .fetch_all(pool)
    .await?;
    Ok(rows
        .into_iter()
        .map(|(user, queued, running)| UserLoad {
            user: Some(user).filter(|u| !u.is_empty()),
            queued,
            running,
        })
        .collect())
}

/// The service's build, configuration and load: jobs and sweeps by state.
#[utoipa::path(get, path = "/v1/status", tag = "meta",
    responses((status = 200, description = "The service's state", body = ServiceStatus)))]
pub async fn status(State(st): State<AppState>) -> Result<Json<ServiceStatus>, ApiError> {
    let cores = crate::pair::cores();
    Ok(Json(ServiceStatus {
        version: crate::VERSION.into(),
        commit: crate::COMMIT.map(str::to_owned),
        build: crate::build_key(),
        started_at: st.started_at.clone(),
        workers: st.config.workers,
        sweep_threads: super::sweeps::sweep_threads(st.config.workers, cores),
        cores,
        job_time_limit_s: st.config.job_time_limit.as_secs_f64(),
        memory_budget_mb: st.memory_budget().map(|b| b as f64 / (1u64 << 20) as f64),
        memory_reserved_mb: st.reserved.load(std::sync::atomic::Ordering::SeqCst) as f64
            / (1u64 << 20) as f64,
        jobs: counts(&st.pool, "jobs").await?,
        sweeps: counts(&st.pool, "sweeps").await?,
        users: users(&st.pool).await?,
    }))
}

/// This API's OpenAPI 3.1 document (the one committed as `openapi/openapi.json`).
#[utoipa::path(get, path = "/openapi.json", tag = "meta",
    responses((status = 200, description = "OpenAPI document", body = Object)))]
pub async fn openapi_json() -> impl IntoResponse {
    static DOC: OnceLock<String> = OnceLock::new();
    let doc = DOC.get_or_init(crate::service::openapi::document).clone();
    ([(header::CONTENT_TYPE, "application/json")], doc)
}
