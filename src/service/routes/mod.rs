//! Routes, one module per feature; layers are added once in `service::router`.

pub mod interactions;
pub mod jobs;
pub mod meta;
pub mod sweeps;
pub mod watch;

use axum::Router;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::db::Deleted;
use super::error::ApiError;
use super::AppState;

/// The answer to `DELETE /v1/jobs/{id}` or `DELETE /v1/sweeps/{id}`.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct Deletion {
    pub id: String,
    pub deleted: bool,
    /// The first job (or sweep) that was served from the deleted one
    /// (`reused_from`): it now holds the documents, and the others served
    /// from the deleted one are served from it. Absent when there was none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub heir: Option<String>,
}

/// A deletion's outcome as an answer: `what` is "job" or "sweep".
pub(crate) fn deletion(what: &str, id: String, d: Deleted) -> Result<Deletion, ApiError> {
    match d {
        Deleted::NotFound => Err(ApiError::NotFound(format!("no {what} with id {id}"))),
        Deleted::Unfinished(s) => Err(ApiError::Conflict(format!(
            "{what} {id} is {s}: cancel it first (POST /v1/{what}s/{id}/cancel), then delete it"
        ))),
        Deleted::Done { heir } => {
            tracing::info!(%id, heir = ?heir, "{what} deleted");
            Ok(Deletion {
                id,
                deleted: true,
                heir,
            })
        }
    }
}

pub fn router() -> Router<AppState> {
    Router::new()
        .merge(jobs::router())
        .merge(interactions::router())
        .merge(sweeps::router())
        .merge(meta::router())
        .merge(watch::router())
        .merge(super::pictures::router())
        .fallback(|| async { ApiError::NotFound("no such route".into()) })
}
