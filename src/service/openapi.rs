//! The OpenAPI 3.1 document, generated from the handlers (utoipa-axum `routes!`).

use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::error::{FieldError, Problem};
use super::routes::{
    assessments, drivers, evaluations, health, jobs, scenarios, snapshots, stream,
};
use super::state::AppState;

/// Where the document is served.
pub const OPENAPI_PATH: &str = "/openapi.json";
/// Where the docs UI is served.
pub const DOCS_PATH: &str = "/docs";

/// The document's fixed parts; the paths come from [`api_router`].
#[derive(OpenApi)]
#[openapi(
    info(
        title = "tdsteer",
        description = "Task-Difficulty Homeostasis steering model (Mozaffari & Nahvi) as an \
            HTTP service. SI units and radians; world frame x forward, y left, yaw \
            counter-clockwise; steering angles are road-wheel angles unless named otherwise. \
            Errors are RFC 9457 problem+json with JSON pointers to the offending fields."
    ),
    tags(
        (name = "snapshots", description = "Evaluate a traffic snapshot, or assess it over a horizon"),
        (name = "evaluations", description = "Stored evaluations"),
        (name = "drivers", description = "Driver profiles and fits of their parameters"),
        (name = "health", description = "Probes"),
        (name = "jobs", description = "Scenario batch jobs: queued, persisted, resumable"),
        (name = "scenarios", description = "Built-in scenarios and interactive runs"),
    ),
    components(schemas(Problem, FieldError))
)]
pub struct ApiDoc;

/// The API's routes with their documentation, before the state is attached.
pub fn api_router() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(health::healthz))
        .routes(routes!(health::readyz))
        .routes(routes!(super::metrics::metrics))
        .routes(routes!(snapshots::evaluate))
        .routes(routes!(assessments::assess))
        .routes(routes!(assessments::get_assessment))
        .routes(routes!(assessments::get_plot))
        .routes(routes!(assessments::list_session))
        .routes(routes!(evaluations::get_evaluation))
        .routes(routes!(evaluations::list_session))
        .routes(routes!(stream::stream))
        .routes(routes!(jobs::submit, jobs::list_jobs))
        .routes(routes!(jobs::get_job, jobs::delete_job))
        .routes(routes!(jobs::list_runs))
        .routes(routes!(jobs::get_trace))
        .routes(routes!(jobs::get_plot))
        .routes(routes!(jobs::cancel_job))
        .routes(routes!(jobs::job_events))
        .routes(routes!(scenarios::builtins))
        .routes(routes!(scenarios::run))
        .routes(routes!(drivers::create_driver, drivers::list_drivers))
        .routes(routes!(drivers::get_driver, drivers::delete_driver))
        .merge(
            OpenApiRouter::new()
                .routes(routes!(drivers::create_fit, drivers::list_fits))
                // The handler bounds the body by `--max-fit-body-bytes` itself (the declared
                // length first, then the bytes as they arrive).
                .layer(axum::extract::DefaultBodyLimit::disable()),
        )
        .routes(routes!(drivers::get_fit))
        .routes(routes!(drivers::steering_plot))
}

/// The generated OpenAPI document, with the examples of [`super::examples`].
pub fn document() -> utoipa::openapi::OpenApi {
    let mut document = api_router().into_openapi();
    super::examples::add_examples(&mut document);
    super::contract::add_contract(&mut document);
    document
}

/// The generated document as pretty JSON, as committed in `openapi/openapi.json`.
pub fn document_json() -> String {
    // A document built from derives serializes without error.
    document()
        .to_pretty_json()
        .expect("the generated OpenAPI document serializes")
}
