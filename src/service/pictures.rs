//! Pictures and the dashboard (issue 7): `GET /` serves the dashboard
//! embedded in the binary; `GET /v1/jobs/{id}/NAME.svg` draws a finished
//! job's pictures from its stored documents (`render::job`); `GET
//! /v1/jobs/{id}/pictures` lists them (the dashboard follows a job with
//! `routes::watch`). `GET /v1/sweeps/{id}/NAME.svg`
//! draws a sweep's plots from its stored result (`render::sweep`) and `GET
//! /v1/sweeps/{id}/pictures` lists them. Every `NAME.svg` is also served as
//! `NAME.png` (same query, plus `scale`), rasterised by `render::png`.
//!
//! Job picture query parameters: `zoom` (half-width of a window about the
//! dipole centre, r0), `clip` (colour-scale saturation), `quantile` (of
//! `|eps|` the scale saturates at, default 0.95), `kind` (`tensile` or
//! `compressive`, for the class map and the histogram), `width` (pixels),
//! `deformed=0` (draw the reference network). Sweep picture parameters:
//! `kind` (cluster plot), `map` (which interaction map). PNG: `scale`
//! (pixels per SVG unit, 0.25 to 4, default 1).

use axum::extract::{Path, RawQuery, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::render::job::{JobDocs, PictureQuery, PICTURES};
use crate::render::sweep::{SweepDocs, SweepQuery, PICTURES as SWEEP_PICTURES};
use crate::service::db::{self, Document};
use crate::service::error::{ApiError, ErrorBody};
use crate::service::routes::sweeps;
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
        .route("/v1/sweeps/{id}/pictures", get(sweep_list));
    for name in PICTURES {
        for format in [Format::Svg, Format::Png] {
            r = r.route(
                &format!("/v1/jobs/{{id}}/{name}.{}", format.ext()),
                get(
                    move |st: State<AppState>, id: Path<String>, q: RawQuery, h: HeaderMap| {
                        picture(st, id, q, h, name, format)
                    },
                ),
            );
        }
    }
    for name in SWEEP_PICTURES {
        for format in [Format::Svg, Format::Png] {
            r = r.route(
                &format!("/v1/sweeps/{{id}}/{name}.{}", format.ext()),
                get(
                    move |st: State<AppState>, id: Path<String>, q: RawQuery, h: HeaderMap| {
                        sweep_picture(st, id, q, h, name, format)
                    },
                ),
            );
        }
    }
    r
}

/// How a picture is served.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Svg,
    Png,
}

impl Format {
    fn ext(self) -> &'static str {
        match self {
            Format::Svg => "svg",
            Format::Png => "png",
        }
    }

    fn content_type(self) -> &'static str {
        match self {
            Format::Svg => "image/svg+xml",
            Format::Png => "image/png",
        }
    }
}

/// The picture response: an SVG as drawn, or its rasterisation at `scale`
/// (done on the blocking pool).
async fn encode(
    svg: String,
    format: Format,
    scale: Option<f64>,
    etag: String,
) -> Result<Response, ApiError> {
    let body: Vec<u8> = match format {
        Format::Svg => svg.into_bytes(),
        Format::Png => tokio::task::spawn_blocking(move || {
            crate::render::png::svg_to_png(&svg, scale.unwrap_or(1.0))
        })
        .await
        .map_err(|e| anyhow::anyhow!("png task: {e}"))?
        .map_err(|e| anyhow::anyhow!("rasterising: {e}"))?,
    };
    Ok((
        [
            (header::CONTENT_TYPE, format.content_type().to_string()),
            (header::CACHE_CONTROL, "private, max-age=3600".to_string()),
            (header::ETAG, etag),
        ],
        body,
    )
        .into_response())
}

fn not_modified(headers: &HeaderMap, etag: &str) -> bool {
    headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v == etag)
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

/// One picture: its SVG and PNG URLs.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PictureLink {
    /// `strain`, `clusters`, ... (the file name without extension).
    pub name: String,
    /// The SVG.
    pub href: String,
    /// The same picture as PNG.
    pub png: String,
    /// Which interaction map (sweep `map` pictures only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub map: Option<usize>,
}

/// The pictures a job or sweep has.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PictureList {
    pub pictures: Vec<PictureLink>,
}

impl PictureLink {
    fn new(base: &str, name: &str, map: Option<usize>) -> PictureLink {
        let q = map.map(|k| format!("?map={k}")).unwrap_or_default();
        PictureLink {
            name: name.to_string(),
            href: format!("{base}/{name}.svg{q}"),
            png: format!("{base}/{name}.png{q}"),
            map,
        }
    }
}

/// The pictures of a job (documentation of the routes; the router adds one
/// literal route per name and format).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum JobPicture {
    /// Bond strain map.
    Strain,
    /// Tensile and compressive cluster nodes.
    Clusters,
    /// Two-dipole node classes (common, gained, shielded).
    Interaction,
    /// Strain-energy decay per annulus (needs `analysis.decay`).
    Decay,
    /// Strain histogram (needs `analysis.histogram`).
    Histogram,
}

/// The plots of a sweep.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum SweepPicture {
    /// `|E_int|` against separation, log-log, `d^-2` guide, error bars over seeds.
    Interaction,
    /// Cluster `N` and `Rg` against force (needs a `force` axis).
    Clusters,
    /// The linear-response interaction map as a heat map (needs `map`).
    Map,
}

impl JobPicture {
    pub const ALL: [JobPicture; 5] = [
        JobPicture::Strain,
        JobPicture::Clusters,
        JobPicture::Interaction,
        JobPicture::Decay,
        JobPicture::Histogram,
    ];
}

impl SweepPicture {
    pub const ALL: [SweepPicture; 3] = [
        SweepPicture::Interaction,
        SweepPicture::Clusters,
        SweepPicture::Map,
    ];
}

/// Query parameters of a job picture.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[allow(dead_code)] // documentation only; parsing is `PictureQuery::parse`
pub struct JobPictureParams {
    /// Half-width of a window about the dipole centre, r0 (maps).
    zoom: Option<f64>,
    /// Colour-scale saturation strain (strain map).
    clip: Option<f64>,
    /// Quantile of `|eps|` the colour scale saturates at (default 0.95).
    quantile: Option<f64>,
    /// `tensile` (default) or `compressive` (class map, histogram).
    kind: Option<String>,
    /// Map width in pixels (200 to 4000, default 860).
    width: Option<f64>,
    /// `0`/`false`: draw the reference network even when the displacement is known.
    deformed: Option<bool>,
    /// PNG only: pixels per SVG unit (0.25 to 4, default 1; capped at 32 Mpixel).
    scale: Option<f64>,
}

/// Query parameters of a sweep picture.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
#[allow(dead_code)] // documentation only; parsing is `SweepQuery::parse`
pub struct SweepPictureParams {
    /// `tensile` (default) or `compressive` (cluster plot).
    kind: Option<String>,
    /// Which interaction map (network group), default 0 (map plot).
    map: Option<usize>,
    /// PNG only: pixels per SVG unit (0.25 to 4, default 1; capped at 32 Mpixel).
    scale: Option<f64>,
}

/// An SVG document.
#[derive(ToSchema)]
#[schema(value_type = String)]
#[allow(dead_code)]
pub struct SvgImage(String);

/// A PNG image.
#[derive(ToSchema)]
#[schema(value_type = String, format = Binary)]
#[allow(dead_code)]
pub struct PngImage(Vec<u8>);

#[utoipa::path(get, path = "/v1/jobs/{id}/{picture}.svg", tag = "pictures", operation_id = "job_picture_svg",
    params(("id" = String, Path, description = "Job id (uuid)"),
        ("picture" = JobPicture, Path, description = "Which picture"), JobPictureParams),
    responses(
        (status = 200, description = "The picture", content_type = "image/svg+xml", body = inline(SvgImage),
            headers(("ETag" = String, description = "Names job, picture, format and query"))),
        (status = 304, description = "Not modified (`If-None-Match`)"),
        (status = 404, description = "No such job, or it has no such picture (its spec did not ask for that analysis)", body = ErrorBody),
        (status = 409, description = "The job has not succeeded", body = ErrorBody),
    ))]
#[allow(dead_code)] // documentation only: served by `picture`
pub async fn job_svg_doc() {}

#[utoipa::path(get, path = "/v1/jobs/{id}/{picture}.png", tag = "pictures", operation_id = "job_picture_png",
    params(("id" = String, Path, description = "Job id (uuid)"),
        ("picture" = JobPicture, Path, description = "Which picture"), JobPictureParams),
    responses(
        (status = 200, description = "The picture rasterised (embedded DejaVu Sans font)", content_type = "image/png", body = inline(PngImage),
            headers(("ETag" = String, description = "Names job, picture, format and query"))),
        (status = 304, description = "Not modified (`If-None-Match`)"),
        (status = 404, description = "No such job, or it has no such picture", body = ErrorBody),
        (status = 409, description = "The job has not succeeded", body = ErrorBody),
    ))]
#[allow(dead_code)] // documentation only: served by `picture`
pub async fn job_png_doc() {}

#[utoipa::path(get, path = "/v1/sweeps/{id}/{picture}.svg", tag = "pictures", operation_id = "sweep_picture_svg",
    params(("id" = String, Path, description = "Sweep id (uuid)"),
        ("picture" = SweepPicture, Path, description = "Which plot"), SweepPictureParams),
    responses(
        (status = 200, description = "The plot", content_type = "image/svg+xml", body = inline(SvgImage),
            headers(("ETag" = String, description = "Names sweep, plot, format and query"))),
        (status = 304, description = "Not modified (`If-None-Match`)"),
        (status = 404, description = "No such sweep, or it has no data for this plot (the message says why)", body = ErrorBody),
        (status = 409, description = "The sweep has no results (queued, running or failed)", body = ErrorBody),
    ))]
#[allow(dead_code)] // documentation only: served by `sweep_picture`
pub async fn sweep_svg_doc() {}

#[utoipa::path(get, path = "/v1/sweeps/{id}/{picture}.png", tag = "pictures", operation_id = "sweep_picture_png",
    params(("id" = String, Path, description = "Sweep id (uuid)"),
        ("picture" = SweepPicture, Path, description = "Which plot"), SweepPictureParams),
    responses(
        (status = 200, description = "The plot rasterised (embedded DejaVu Sans font)", content_type = "image/png", body = inline(PngImage),
            headers(("ETag" = String, description = "Names sweep, plot, format and query"))),
        (status = 304, description = "Not modified (`If-None-Match`)"),
        (status = 404, description = "No such sweep, or it has no data for this plot", body = ErrorBody),
        (status = 409, description = "The sweep has no results (queued, running or failed)", body = ErrorBody),
    ))]
#[allow(dead_code)] // documentation only: served by `sweep_picture`
pub async fn sweep_png_doc() {}

#[utoipa::path(get, path = "/v1/jobs/{id}/pictures", tag = "pictures", operation_id = "job_pictures",
    params(("id" = String, Path, description = "Job id (uuid)")),
    responses(
        (status = 200, description = "The pictures this job has", body = PictureList),
        (status = 404, description = "No such job", body = ErrorBody),
        (status = 409, description = "The job has not succeeded", body = ErrorBody),
    ))]
pub async fn list(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<PictureList>, ApiError> {
    let (id, docs) = docs(&st, &raw).await?;
    let base = format!("/v1/jobs/{id}");
    let pictures = docs
        .available()
        .into_iter()
        .map(|n| PictureLink::new(&base, n, None))
        .collect();
    Ok(Json(PictureList { pictures }))
}

async fn picture(
    State(st): State<AppState>,
    Path(raw): Path<String>,
    RawQuery(q): RawQuery,
    headers: HeaderMap,
    name: &'static str,
    format: Format,
) -> Result<Response, ApiError> {
    let q = q.unwrap_or_default();
    // A succeeded job's documents never change: the id, picture, format
    // and query name the picture.
    let etag = format!("\"{}-{name}.{}-{:x}\"", raw, format.ext(), fnv(&q));
    if not_modified(&headers, &etag) {
        // Still check that the job exists and succeeded.
        docs_status(&st, &raw).await?;
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, etag)]).into_response());
    }
    let (_, docs) = docs(&st, &raw).await?;
    let query = PictureQuery::parse(&q);
    let scale = query.scale;
    let svg = tokio::task::spawn_blocking(move || docs.picture(name, &query))
        .await
        .map_err(|e| anyhow::anyhow!("picture task: {e}"))?
        .ok_or_else(|| {
            ApiError::NotFound(format!(
                "job {raw} has no {name} picture (its spec did not ask for that analysis)"
            ))
        })?;
    encode(svg, format, scale, etag).await
}

/// The documents of a sweep that has results: succeeded, or cancelled
/// with its partial results (404 unknown, 409 otherwise).
async fn sweep_docs(st: &AppState, raw: &str) -> Result<(String, SweepDocs), ApiError> {
    let stored = sweeps::stored(&st.pool, raw).await?;
    let Some(result) = stored.result else {
        return Err(ApiError::Conflict(format!(
            "sweep {} is {} and has no pictures (yet)",
            stored.id, stored.status
        )));
    };
    let spec = stored.spec;
    let id = stored.id.clone();
    let docs = tokio::task::spawn_blocking(move || SweepDocs::from_json(&result, Some(&spec)))
        .await
        .map_err(|e| anyhow::anyhow!("picture task: {e}"))?
        .map_err(|e| anyhow::anyhow!("sweep {id}: {e}"))?;
    Ok((stored.id, docs))
}

#[utoipa::path(get, path = "/v1/sweeps/{id}/pictures", tag = "pictures", operation_id = "sweep_pictures",
    params(("id" = String, Path, description = "Sweep id (uuid)")),
    responses(
        (status = 200, description = "The plots this sweep has (`interaction`: E_int against separation; `clusters`: N and Rg against force; `map`: one per interaction map)", body = PictureList),
        (status = 404, description = "No such sweep", body = ErrorBody),
        (status = 409, description = "Not finished: no results yet (or it failed)", body = ErrorBody),
    ))]
pub async fn sweep_list(
    State(st): State<AppState>,
    Path(raw): Path<String>,
) -> Result<Json<PictureList>, ApiError> {
    let (id, docs) = sweep_docs(&st, &raw).await?;
    let base = format!("/v1/sweeps/{id}");
    let mut pictures = Vec::new();
    for n in docs.available() {
        if n == "map" {
            pictures.extend((0..docs.maps()).map(|k| PictureLink::new(&base, n, Some(k))));
        } else {
            pictures.push(PictureLink::new(&base, n, None));
        }
    }
    Ok(Json(PictureList { pictures }))
}

async fn sweep_picture(
    State(st): State<AppState>,
    Path(raw): Path<String>,
    RawQuery(q): RawQuery,
    headers: HeaderMap,
    name: &'static str,
    format: Format,
) -> Result<Response, ApiError> {
    let q = q.unwrap_or_default();
    // A stored sweep result never changes.
    let etag = format!("\"sweep-{}-{name}.{}-{:x}\"", raw, format.ext(), fnv(&q));
    if not_modified(&headers, &etag) {
        sweep_docs(&st, &raw).await?;
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, etag)]).into_response());
    }
    let (id, docs) = sweep_docs(&st, &raw).await?;
    let query = SweepQuery::parse(&q);
    let scale = query.scale;
    let svg = tokio::task::spawn_blocking(move || docs.picture(name, &query))
        .await
        .map_err(|e| anyhow::anyhow!("picture task: {e}"))?
        .map_err(|why| ApiError::NotFound(format!("sweep {id} has no {name} plot: {why}")))?;
    encode(svg, format, scale, etag).await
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn documented_picture_names_are_the_served_ones() {
        let names = |v: Vec<serde_json::Value>| -> Vec<String> {
            v.into_iter()
                .map(|x| x.as_str().unwrap().to_string())
                .collect()
        };
        let job: Vec<_> = JobPicture::ALL
            .iter()
            .map(|p| serde_json::to_value(p).unwrap())
            .collect();
        assert_eq!(names(job), PICTURES);
        let sweep: Vec<_> = SweepPicture::ALL
            .iter()
            .map(|p| serde_json::to_value(p).unwrap())
            .collect();
        assert_eq!(names(sweep), SWEEP_PICTURES);
    }
}
