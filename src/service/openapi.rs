//! The OpenAPI 3.1 document, generated from the handlers and types. The
//! committed `openapi/openapi.json` must equal it (test `openapi_drift`).

use utoipa::OpenApi;

use super::db::Interaction;
use super::error::{ErrorBody, ErrorDetail};
use super::pictures::{JobPicture, PictureLink, PictureList, SweepPicture};
use super::routes::interactions::InteractionList;
use super::routes::jobs::{Job, JobLinks, JobList, JobProgress, JobStatus, SceneSpecDoc};
use super::routes::meta::{Health, ServiceStatus, UserLoad};
use super::routes::sweeps::{
    PointCounts, SweepCache, SweepJob, SweepLinks, SweepList, SweepSpecDoc,
};
use super::routes::Deletion;

#[derive(OpenApi)]
#[openapi(
    info(
        title = "fibernet",
        description = "Force transmission in elastic fiber networks: submit scene specs as jobs, poll them, fetch results. Errors are always `{\"error\": {\"code\", \"message\", \"field\"}}`."
    ),
    paths(
        super::routes::jobs::submit,
        super::routes::jobs::list,
        super::routes::jobs::status,
        super::routes::jobs::result,
        super::routes::jobs::strains,
        super::routes::jobs::clusters,
        super::routes::jobs::cancel,
        super::routes::jobs::delete,
        super::routes::watch::wait,
        super::routes::watch::job_events,
        super::routes::watch::sweep_events,
        super::routes::interactions::list,
        super::routes::sweeps::submit,
        super::routes::sweeps::list,
        super::routes::sweeps::status,
        super::routes::sweeps::results,
        super::routes::sweeps::cancel,
        super::routes::sweeps::delete,
        super::pictures::list,
        super::pictures::job_svg_doc,
        super::pictures::job_png_doc,
        super::pictures::sweep_list,
        super::pictures::sweep_svg_doc,
        super::pictures::sweep_png_doc,
        super::routes::meta::healthz,
        super::routes::meta::status,
        super::routes::meta::openapi_json,
    ),
    components(schemas(
        Job, JobLinks, JobList, JobProgress, JobStatus, SceneSpecDoc,
        ErrorBody, ErrorDetail, Interaction, InteractionList, Health,
        SweepJob, SweepLinks, SweepCache, PointCounts, SweepSpecDoc, SweepList,
        PictureList, PictureLink, JobPicture, SweepPicture, Deletion,
        ServiceStatus, UserLoad
    )),
    tags(
        (name = "jobs", description = "Scene jobs"),
        (name = "interactions", description = "Two-dipole interaction energies"),
        (name = "sweeps", description = "Parameter sweeps and studies (one worker runs a sweep whole, sharing sub-solves)"),
        (name = "pictures", description = "Pictures of jobs and plots of sweeps, SVG or PNG (`NAME.svg`, `NAME.png`)"),
        (name = "meta", description = "Liveness, the service's state and load, and the API description"),
    )
)]
pub struct ApiDoc;

/// The document as served and committed (pretty JSON, trailing newline).
pub fn document() -> String {
    let mut s = ApiDoc::openapi()
        .to_pretty_json()
        .expect("OpenAPI document serialises");
    s.push('\n');
    s
}
