//! Routes, one module per feature; layers are added once in `service::router`.

pub mod interactions;
pub mod jobs;
pub mod meta;
pub mod sweeps;

use axum::Router;

use super::error::ApiError;
use super::AppState;

pub fn router() -> Router<AppState> {
    Router::new()
        .merge(jobs::router())
        .merge(interactions::router())
        .merge(sweeps::router())
        .merge(meta::router())
        .merge(super::pictures::router())
        .fallback(|| async { ApiError::NotFound("no such route".into()) })
}
