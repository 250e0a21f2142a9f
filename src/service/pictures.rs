//! Pictures and the dashboard (issue 7): `GET /` serves the dashboard
//! embedded in the binary; `GET /v1/jobs/{id}/NAME.svg` draws a finished
//! job's pictures from its stored documents (`render::job`); `GET
//! /v1/jobs/{id}/pictures` lists them; `GET /v1/jobs/{id}/wait` long-polls a
//! job until it leaves its current state.
//!
//! Picture query parameters: `zoom` (half-width of a window about the
//! dipole centre, r0), `clip` (colour-scale saturation), `quantile` (of
//! `|eps|` the scale saturates at, default 0.95), `kind` (`tensile` or
//! `compressive`, for the class map and the histogram), `width` (pixels),
//! `deformed=0` (draw the reference network).

use std::time::{Duration, Instant};

use axum::extract::{Path, Query, RawQuery, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::Deserialize;
use serde_json::json;

use crate::render::job::{JobDocs, PictureQuery, PICTURES};
use crate::service::db::{self, Document};
use crate::service::error::ApiError;
use crate::service::routes::jobs::Job;
use crate::service::AppState;

const HTML: &str = include_str!("../../assets/dashboard.html");
const JS: &str = include_str!("../../assets/dashboard.js");
const CSS: &str = include_str!("../../assets/dashboard.css");

pub fn router() -> Router<AppState> {
    let mut r = Router::new()
        .route(
            "/",
            get(|| async { asset("text/html; charset=utf-8", HTML) }),
        )
        .route(
            "/dashboard.js",
            get(|| async { asset("text/javascript; charset=utf-8", JS) }),
        )
        .route(
            "/dashboard.css",
            get(|| async { asset("text/css; charset=utf-8", CSS) }),
        )
        .route("/v1/jobs/{id}/pictures", get(list))
        .route("/v1/jobs/{id}/wait", get(wait));
    for name in PICTURES {
        r = r.route(
            &format!("/v1/jobs/{{id}}/{name}.svg"),
            get(
                move |st: State<AppState>, id: Path<String>, q: RawQuery, h: HeaderMap| {
                    picture(st, id, q, h, name)
                },
            ),
        );
    }
    r
}

fn asset(content_type: &'static str, body: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, content_type),
            (header::CACHE_CONTROL, "no-cache"),
        ],
        body,
    )
        .into_response()
}

fn job_id(raw: &str) -> Result<String, ApiError> {
    uuid::Uuid::parse_str(raw)
        .map(|u| u.hyphenated().to_string())
        .map_err(|_| ApiError::job_not_found(raw))
}

/// The documents of a succeeded job (409 otherwise).
async fn docs(st: &AppState, raw: &str) -> Result<(String, JobDocs), ApiError> {
    let id = job_id(raw)?;
    let job = db::get_job(&st.pool, &id)
        .await?
        .ok_or_else(|| ApiError::job_not_found(raw))?;
    if job.status != "succeeded" {
        return Err(ApiError::Conflict(format!(
            "job {} is {} and has no pictures",
            job.id, job.status
        )));
    }
    let missing = || anyhow::anyhow!("succeeded job {id} has no stored result");
    let result = db::get_document(&st.pool, &id, Document::Result)
        .await?
        .ok_or_else(missing)?;
    let strains = db::get_document(&st.pool, &id, Document::Strains)
        .await?
        .ok_or_else(missing)?;
    let clusters = db::get_document(&st.pool, &id, Document::Clusters).await?;
    let docs = tokio::task::spawn_blocking(move || {
        JobDocs::from_json(&result, &strains, clusters.as_deref())
    })
    .await
    .map_err(|e| anyhow::anyhow!("picture task: {e}"))?
    .map_err(|e| anyhow::anyhow!("job {id}: {e}"))?;
    Ok((id, docs))
}

async fn list(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<serde_json::Value>, ApiError> {
    let (id, docs) = docs(&st, &raw).await?;
    let pictures: Vec<_> = docs
        .available()
        .into_iter()
        .map(|n| json!({"name": n, "href": format!("/v1/jobs/{id}/{n}.svg")}))
        .collect();
    Ok(Json(json!({ "pictures": pictures })))
}

async fn picture(
    State(st): State<AppState>,
    Path(raw): Path<String>,
    RawQuery(q): RawQuery,
    headers: HeaderMap,
    name: &'static str,
) -> Result<Response, ApiError> {
    let q = q.unwrap_or_default();
    // A succeeded job's documents never change: the id, picture and query
    // name the picture.
    let etag = format!("\"{}-{name}-{:x}\"", raw, fnv(&q));
    if headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v == etag)
    {
        // Still check that the job exists and succeeded.
        docs_status(&st, &raw).await?;
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, etag)]).into_response());
    }
    let (_, docs) = docs(&st, &raw).await?;
    let query = PictureQuery::parse(&q);
    let svg = tokio::task::spawn_blocking(move || docs.picture(name, &query))
        .await
        .map_err(|e| anyhow::anyhow!("picture task: {e}"))?
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "job {raw} has no {name} picture (its spec did not ask for that analysis)"
            ))
        })?;
    Ok((
        [
            (header::CONTENT_TYPE, "image/svg+xml".to_string()),
            (header::CACHE_CONTROL, "private, max-age=3600".to_string()),
            (header::ETAG, etag),
        ],
        svg,
    )
        .into_response())
}

async fn docs_status(st: &AppState, raw: &str) -> Result<(), ApiError> {
    let id = job_id(raw)?;
    let job = db::get_job(&st.pool, &id)
        .await?
        .ok_or_else(|| ApiError::job_not_found(raw))?;
    if job.status != "succeeded" {
        return Err(ApiError::Conflict(format!(
            "job {} is {} and has no pictures",
            job.id, job.status
        )));
    }
    Ok(())
}

fn fnv(s: &str) -> u64 {
    s.bytes().fold(0xcbf2_9ce4_8422_2325, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

#[derive(Debug, Deserialize)]
struct WaitQuery {
    /// Seconds to wait at most (capped below the request timeout).
    timeout: Option<f64>,
}

/// Long-poll: answers with the job as soon as its status differs from the
/// one it had when the request arrived, or it finishes, or `timeout`
/// seconds (default 20) pass.
async fn wait(
    State(st): State<AppState>,
    Path(raw): Path<String>,
    Query(q): Query<WaitQuery>,
) -> Result<Json<Job>, ApiError> {
    let id = job_id(&raw)?;
    let cap = st
        .config
        .request_timeout
        .saturating_sub(Duration::from_secs(2))
        .max(Duration::from_millis(100));
    let limit = Duration::from_secs_f64(q.timeout.unwrap_or(20.0).clamp(0.0, 600.0)).min(cap);
    let start = Instant::now();
    let mut first: Option<String> = None;
    loop {
        let job = db::get_job(&st.pool, &id)
            .await?
            .ok_or_else(|| ApiError::job_not_found(&raw))?;
        let done = !matches!(job.status.as_str(), "queued" | "running");
        let changed = first.as_deref().is_some_and(|s| s != job.status);
        if done || changed || start.elapsed() >= limit {
            return Ok(Json(job.into()));
        }
        first.get_or_insert_with(|| job.status.clone());
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}
