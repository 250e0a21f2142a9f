//! Two-dipole interaction energies across jobs.

use axum::extract::{Query, State};
use axum::routing::get;
use axum::{Json, Router};
use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use crate::service::db::{self, Interaction};
use crate::service::error::ApiError;
use crate::service::AppState;

pub fn router() -> Router<AppState> {
    Router::new().route("/v1/interactions", get(list))
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct InteractionQuery {
    /// Bond occupation probability.
    pub p: Option<String>,
    /// Reduced bending stiffness.
    pub kappa_tilde: Option<String>,
    /// Network seed.
    pub seed: Option<String>,
    /// At most this many rows (1..=10000, default 1000).
    pub limit: Option<String>,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct InteractionList {
    pub items: Vec<Interaction>,
}

fn parse<T: std::str::FromStr>(field: &str, v: &Option<String>) -> Result<Option<T>, ApiError> {
    v.as_deref()
        .map(|s| {
            s.parse::<T>().map_err(|_| ApiError::Invalid {
                field: Some(field.into()),
                message: format!("cannot parse `{s}`"),
            })
        })
        .transpose()
}

/// Interaction energies of finished two-dipole jobs, filtered by network parameters.
#[utoipa::path(get, path = "/v1/interactions", tag = "interactions", params(InteractionQuery),
    responses(
        (status = 200, description = "Matching rows, oldest first", body = InteractionList),
        (status = 422, description = "A bad parameter", body = crate::service::error::ErrorBody),
    ))]
pub async fn list(
    State(st): State<AppState>,
    q: Result<Query<InteractionQuery>, axum::extract::rejection::QueryRejection>,
) -> Result<Json<InteractionList>, ApiError> {
    let Query(q) = q.map_err(|e| ApiError::BadRequest(e.body_text()))?;
    let p: Option<f64> = parse("p", &q.p)?;
    let kappa_tilde: Option<f64> = parse("kappa_tilde", &q.kappa_tilde)?;
    let seed: Option<i64> = parse("seed", &q.seed)?;
    let limit: i64 = parse("limit", &q.limit)?.unwrap_or(1000);
    if !(1..=10_000).contains(&limit) {
        return Err(ApiError::Invalid {
            field: Some("limit".into()),
            message: "must be in [1, 10000]".into(),
        });
    }
    let items = db::list_interactions(&st.pool, p, kappa_tilde, seed, limit).await?;
    Ok(Json(InteractionList { items }))
}
