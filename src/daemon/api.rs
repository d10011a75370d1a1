//! The HTTP control API (axum). JSON in and out; errors are `{"error": …, "help": …}` with a
//! 4xx/5xx status. When a token is configured, every request needs
//! `Authorization: Bearer <token>`. See docs/daemon.md for the reference. The operator
//! console's page and files (`/`, `/console/…`, see [`super::console`]) are served without a
//! token: they hold no data, and every API call the page makes carries it.

use std::collections::BTreeMap;
use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::extract::{Path, Query, Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::{self, Next};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures::Stream;
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast;

use crate::machine::control::OperatorCommand;

use super::config::PathsConfig;

use super::console::{self, SheetView};
use super::error::DaemonError;
use super::knitting::{DaemonEvent, MachineHub, MachineView};
use super::planning::{self, PlanningCancels};
use super::store::{Delivery, Job, Store};

/// What the handlers share.
#[derive(Clone)]
pub struct ApiState {
    pub store: Arc<Store>,
    pub hub: Arc<MachineHub>,
    pub events: broadcast::Sender<DaemonEvent>,
    pub token: Option<String>,
    /// Cancel requests of jobs still being planned.
    pub cancels: Arc<PlanningCancels>,
    /// The configured folders: paths in responses are given relative to them.
    pub paths: PathsConfig,
}

/// Paths in API responses are relative to the configured folders, so that a client learns
/// nothing about the host's file system layout beyond what it was told (docs/daemon.md "Paths
/// in responses"): `design_dir` and `spool_path` to `[paths] state`, `out_dir` to
/// `[paths] output`, `failed_dir` to `[paths] failed`, `outputs` and `dat` to the job's
/// `out_dir`. A path outside its folder (a store written by an older layout) is cut to its
/// file name rather than shown whole.
fn relative_to(path: &std::path::Path, root: &std::path::Path) -> std::path::PathBuf {
    match path.strip_prefix(root) {
        Ok(rel) => rel.to_path_buf(),
        Err(_) => path.file_name().map(Into::into).unwrap_or_default(),
    }
}

impl PathsConfig {
    fn public_job(&self, mut job: Job) -> Job {
        let out_dir = job.out_dir.clone();
        job.design_dir = relative_to(&job.design_dir, &self.state);
        job.out_dir = relative_to(&out_dir, &self.output);
        job.failed_dir = job.failed_dir.map(|d| relative_to(&d, &self.failed));
        job.outputs = job
            .outputs
            .iter()
            .map(|o| relative_to(o, &out_dir))
            .collect();
        job.dat = job.dat.map(|d| relative_to(&d, &out_dir));
        job
    }

    fn public_delivery(&self, mut d: Delivery) -> Delivery {
        d.spool_path = relative_to(&d.spool_path, &self.state);
        d
    }

    fn public_deliveries(&self, ds: Vec<Delivery>) -> Vec<Delivery> {
        ds.into_iter().map(|d| self.public_delivery(d)).collect()
    }
}

/// `GET /v1/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusView {
    pub version: String,
    /// Number of jobs per state.
    pub jobs: BTreeMap<String, u64>,
    /// DAT files not yet on the share.
    pub spool_backlog: Vec<Delivery>,
    pub machines: Vec<MachineView>,
}

/// `GET /v1/jobs/{id}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JobDetail {
    #[serde(flatten)]
    pub job: Job,
    /// The plan's `report.json`, when planned.
    pub report: Option<serde_json::Value>,
    pub deliveries: Vec<Delivery>,
}

/// `POST /v1/jobs/{id}/knit` body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnitBody {
    pub machine: String,
    /// Resume at the saved cursor without asking (default false: the operator confirms).
    #[serde(default)]
    pub auto_confirm: bool,
}

/// Error body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorBody {
    pub error: String,
    pub help: Option<String>,
}

/// `GET /v1/jobs` query: a page of the job list, oldest first.
#[derive(Debug, Deserialize)]
pub struct JobsQuery {
    #[serde(default)]
    pub offset: u64,
    /// Jobs per page (default [`DEFAULT_PAGE`], at most [`MAX_PAGE`]).
    pub limit: Option<u64>,
    /// The newest this many jobs (still oldest first) instead of `offset`/`limit`.
    pub recent: Option<u64>,
}

/// Jobs in one `GET /v1/jobs` page unless `limit` says otherwise.
pub const DEFAULT_PAGE: u64 = 100;
/// The largest page: a response stays a few MB however many jobs the store holds.
pub const MAX_PAGE: u64 = 1000;
/// The header with the number of jobs in all pages.
pub const TOTAL_HEADER: &str = "x-total-count";

/// `GET /v1/events` query.
#[derive(Debug, Deserialize)]
pub struct EventsQuery {
    /// Only events of this job.
    pub job: Option<String>,
}

struct ApiError(StatusCode, DaemonError);

impl From<DaemonError> for ApiError {
    fn from(e: DaemonError) -> Self {
        let status = match &e {
            DaemonError::NoSuchJob { .. }
            | DaemonError::NoSuchMachine { .. }
            | DaemonError::NoPlanFile { .. } => StatusCode::NOT_FOUND,
            DaemonError::WrongState { .. }
            | DaemonError::MachineBusy { .. }
            | DaemonError::PlannedForOther { .. }
            | DaemonError::NotRunning { .. } => StatusCode::CONFLICT,
            _ => StatusCode::INTERNAL_SERVER_ERROR,
        };
        ApiError(status, e)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        use miette::Diagnostic;
        let body = ErrorBody {
            error: self.1.to_string(),
            help: self.1.help().map(|h| h.to_string()),
        };
        (self.0, Json(body)).into_response()
    }
}

/// The router with every endpoint.
pub fn router(state: ApiState) -> Router {
    Router::new()
        .route("/v1/status", get(status))
        .route("/v1/jobs", get(jobs))
        .route("/v1/jobs/{id}", get(job))
        .route("/v1/jobs/{id}/knit", post(knit))
        .route("/v1/jobs/{id}/command", post(command))
        .route("/v1/machines", get(machines))
        .route("/v1/events", get(events))
        .route("/v1/jobs/{id}/sheet", get(sheet))
        .route("/v1/jobs/{id}/map.png", get(map_png))
        .route("/v1/deliveries", get(deliveries))
        .route("/v1/openapi.json", get(openapi))
        .fallback(no_such_route)
        .layer(middleware::from_fn_with_state(state.clone(), auth))
        .merge(console::router())
        .layer(middleware::from_fn(errors_as_json))
        .with_state(state)
}

async fn no_such_route(uri: axum::http::Uri) -> Response {
    let body = ErrorBody {
        error: format!("no such endpoint: {}", crate::text::quote(uri.path())),
        help: Some("docs/daemon.md lists the endpoints of the control API".into()),
    };
    (StatusCode::NOT_FOUND, Json(body)).into_response()
}

/// Every error the API answers is `{"error": …, "help": …}`: axum's own rejections (a body
/// that is not the JSON the endpoint takes, a path it cannot parse, a wrong method) are plain
/// text, so they are rewrapped here, in one place for every route.
async fn errors_as_json(request: Request, next: Next) -> Response {
    let response = next.run(request).await;
    let status = response.status();
    let is_json = response
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"));
    if !(status.is_client_error() || status.is_server_error()) || is_json {
        return response;
    }
    let (parts, body) = response.into_parts();
    let text = axum::body::to_bytes(body, 16 * 1024)
        .await
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_default();
    let error = if text.trim().is_empty() {
        status
            .canonical_reason()
            .unwrap_or("request failed")
            .to_string()
    } else {
        crate::text::quote(text.trim())
    };
    let help = match status {
        StatusCode::METHOD_NOT_ALLOWED => "docs/daemon.md gives the method of each endpoint",
        StatusCode::UNSUPPORTED_MEDIA_TYPE => {
            "send the body as JSON with Content-Type: application/json"
        }
        _ if status.is_client_error() => "docs/daemon.md describes each endpoint's path and body",
        _ => "see the service log (journalctl -u knitd) for the cause",
    };
    let mut out = (
        status,
        Json(ErrorBody {
            error,
            help: Some(help.into()),
        }),
    )
        .into_response();
    if let Some(allow) = parts.headers.get(header::ALLOW) {
        out.headers_mut().insert(header::ALLOW, allow.clone());
    }
    out
}

/// Constant-time comparison, so the token cannot be guessed byte by byte from timings.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

async fn auth(State(state): State<ApiState>, request: Request, next: Next) -> Response {
    if let Some(token) = state.token.as_deref() {
        let given = request
            .headers()
            .get(header::AUTHORIZATION)
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        if !given.is_some_and(|g| same_secret(g.as_bytes(), token.as_bytes())) {
            let body = ErrorBody {
                error: "missing or wrong bearer token".into(),
                help: Some(
                    "pass the [api] token of the config: `knitd ctl --token …` or KNITD_TOKEN"
                        .into(),
                ),
            };
            return (
                StatusCode::UNAUTHORIZED,
                [(header::WWW_AUTHENTICATE, "Bearer")],
                Json(body),
            )
                .into_response();
        }
    }
    next.run(request).await
}

async fn status(State(s): State<ApiState>) -> Result<Json<StatusView>, ApiError> {
    let jobs = s
        .store
        .counts()?
        .into_iter()
        .map(|(state, n)| (state.to_string(), n))
        .collect();
    Ok(Json(StatusView {
        version: env!("CARGO_PKG_VERSION").to_string(),
        jobs,
        spool_backlog: s.paths.public_deliveries(s.store.pending_deliveries(None)?),
        machines: s.hub.machines(),
    }))
}

async fn jobs(
    State(s): State<ApiState>,
    Query(q): Query<JobsQuery>,
) -> Result<impl IntoResponse, ApiError> {
    let total: u64 = s.store.counts()?.iter().map(|(_, n)| n).sum();
    let (offset, limit) = match q.recent {
        Some(recent) => {
            let recent = recent.clamp(1, MAX_PAGE);
            (total.saturating_sub(recent), recent)
        }
        None => (q.offset, q.limit.unwrap_or(DEFAULT_PAGE).clamp(1, MAX_PAGE)),
    };
    let page: Vec<Job> = (s.store.jobs_page(offset, limit)?)
        .into_iter()
        .map(|j| s.paths.public_job(j))
        .collect();
    Ok(([(TOTAL_HEADER, total.to_string())], Json(page)))
}

async fn job(
    State(s): State<ApiState>,
    Path(id): Path<String>,
) -> Result<Json<JobDetail>, ApiError> {
    let job = s.store.job(&id)?;
    let report = std::fs::read(job.out_dir.join("report.json"))
        .ok()
        .and_then(|bytes| serde_json::from_slice(&bytes).ok());
    let deliveries = s.paths.public_deliveries(s.store.deliveries_of(&id)?);
    Ok(Json(JobDetail {
        job: s.paths.public_job(job),
        report,
        deliveries,
    }))
}

async fn knit(
    State(s): State<ApiState>,
    Path(id): Path<String>,
    Json(body): Json<KnitBody>,
) -> Result<(StatusCode, Json<Job>), ApiError> {
    s.hub.start(&id, &body.machine, body.auto_confirm)?;
    Ok((
        StatusCode::ACCEPTED,
        Json(s.paths.public_job(s.store.job(&id)?)),
    ))
}

async fn command(
    State(s): State<ApiState>,
    Path(id): Path<String>,
    Json(cmd): Json<OperatorCommand>,
) -> Result<(StatusCode, Json<Job>), ApiError> {
    let unplanned = matches!(cmd, OperatorCommand::Cancel) && {
        let (store, cancels, failed) = (
            Arc::clone(&s.store),
            Arc::clone(&s.cancels),
            s.paths.failed.clone(),
        );
        let id = id.clone();
        // Moving a design folder is blocking file work: off the runtime.
        tokio::task::spawn_blocking(move || {
            planning::cancel_unplanned(&id, &store, &cancels, &failed)
        })
        .await
        .map_err(|e| DaemonError::Client {
            message: format!("cancel task failed: {e}"),
        })??
    };
    if !unplanned {
        s.hub.command(&id, cmd).await?;
    }
    Ok((
        StatusCode::ACCEPTED,
        Json(s.paths.public_job(s.store.job(&id)?)),
    ))
}

async fn machines(State(s): State<ApiState>) -> Json<Vec<MachineView>> {
    Json(s.hub.machines())
}

/// Runs blocking plan-file work for `id` off the runtime.
async fn with_job<T: Send + 'static>(
    s: &ApiState,
    id: &str,
    work: fn(&Job) -> Result<T, DaemonError>,
) -> Result<T, ApiError> {
    let job = s.store.job(id)?;
    let (id, out_dir) = (job.id.clone(), job.out_dir.clone());
    let done = tokio::task::spawn_blocking(move || work(&job))
        .await
        .map_err(|e| DaemonError::BadPlanFile {
            id,
            path: out_dir,
            reason: format!("the plan reader stopped: {e}"),
        })?;
    Ok(done?)
}

async fn sheet(
    State(s): State<ApiState>,
    Path(id): Path<String>,
) -> Result<Json<SheetView>, ApiError> {
    Ok(Json(with_job(&s, &id, console::sheet).await?))
}

async fn map_png(State(s): State<ApiState>, Path(id): Path<String>) -> Result<Response, ApiError> {
    let png = with_job(&s, &id, console::map_picture).await?;
    Ok(([(header::CONTENT_TYPE, "image/png")], png).into_response())
}

async fn deliveries(State(s): State<ApiState>) -> Result<Json<Vec<Delivery>>, ApiError> {
    Ok(Json(s.paths.public_deliveries(s.store.deliveries()?)))
}

async fn openapi() -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        console::OPENAPI_JSON,
    )
        .into_response()
}

fn event_job(ev: &DaemonEvent) -> &str {
    match ev {
        DaemonEvent::Job { job_id, .. }
        | DaemonEvent::Knit { job_id, .. }
        | DaemonEvent::Progress { job_id, .. }
        | DaemonEvent::Delivery { job_id, .. } => job_id,
    }
}

fn event_name(ev: &DaemonEvent) -> &'static str {
    match ev {
        DaemonEvent::Job { .. } => "job",
        DaemonEvent::Knit { .. } => "knit",
        DaemonEvent::Progress { .. } => "progress",
        DaemonEvent::Delivery { .. } => "delivery",
    }
}

async fn events(
    State(s): State<ApiState>,
    Query(q): Query<EventsQuery>,
) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let rx = s.events.subscribe();
    let stream = futures::stream::unfold((rx, q.job), |(mut rx, filter)| async move {
        loop {
            match rx.recv().await {
                Ok(ev) => {
                    if filter.as_deref().is_some_and(|f| f != event_job(&ev)) {
                        continue;
                    }
                    let data = serde_json::to_string(&ev).unwrap_or_else(|_| "{}".into());
                    let sse = Event::default().event(event_name(&ev)).data(data);
                    return Some((Ok(sse), (rx, filter)));
                }
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    let sse = Event::default().event("lagged").data(n.to_string());
                    return Some((Ok(sse), (rx, filter)));
                }
                Err(broadcast::error::RecvError::Closed) => return None,
            }
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15)))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn secrets_compare_exactly() {
        assert!(same_secret(b"abc", b"abc"));
        assert!(!same_secret(b"abc", b"abd"));
        assert!(!same_secret(b"abc", b"abcd"));
        assert!(!same_secret(b"", b"a"));
    }
}
