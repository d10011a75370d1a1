//! The operator console: one web page for the shop floor, served by the daemon itself at `/`
//! (HTML, CSS and JavaScript compiled into the binary; nothing fetched from elsewhere), and the
//! read-only plan views it needs (the operator sheet per pass, the knitting-map picture and
//! where each course sits on it). The page talks to the control API like `knitd ctl` does,
//! with the API token kept in the browser session (see docs/daemon.md, "Operator console").
//!
//! The page shows what the pipeline (paper §4.4's knitting map, §5.2's SJJ yarns) and the
//! Brother driver produce; it computes nothing of its own.

use std::io::Read;
use std::path::{Path, PathBuf};

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use serde::{Deserialize, Serialize};

use crate::knitmap::CourseRun;
use crate::machine::stream::{NeedleStream, SheetEntry};

use super::error::DaemonError;
use super::store::Job;

const INDEX_HTML: &str = include_str!("index.html");
const CONSOLE_JS: &str = include_str!("console.js");
const CONSOLE_CSS: &str = include_str!("console.css");
const ICON_SVG: &str = include_str!("icon.svg");
/// The API description served at `/v1/openapi.json`.
pub const OPENAPI_JSON: &str = include_str!("openapi.json");

/// The page's own files may only talk to this daemon: no outside scripts, styles, fonts or
/// frames; pictures from the API arrive as blobs.
const CONTENT_SECURITY_POLICY: &str = "default-src 'none'; script-src 'self'; \
     style-src 'self'; img-src 'self' blob:; connect-src 'self'; form-action 'none'; \
     frame-ancestors 'none'; base-uri 'none'";

/// Largest `needles.jsonl` the sheet view reads.
pub const MAX_STREAM_BYTES: u64 = 64 << 20;
/// Largest `knitting_map.json` the layout is read from.
pub const MAX_MAP_BYTES: u64 = 256 << 20;
/// Largest `knitting_map.png` served.
pub const MAX_PICTURE_BYTES: u64 = 128 << 20;

/// The console's routes (public: the page holds no data; every API call it makes carries the
/// token).
pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new()
        .route(
            "/",
            get(|| async { page(INDEX_HTML, "text/html; charset=utf-8") }),
        )
        .route(
            "/console/console.js",
            get(|| async { page(CONSOLE_JS, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/console/console.css",
            get(|| async { page(CONSOLE_CSS, "text/css; charset=utf-8") }),
        )
        .route(
            "/console/icon.svg",
            get(|| async { page(ICON_SVG, "image/svg+xml") }),
        )
}

fn page(body: &'static str, content_type: &'static str) -> Response {
    let mut response = (StatusCode::OK, body).into_response();
    let headers = response.headers_mut();
    headers.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    // A new knitd binary brings new files: the browser checks each time (they are small).
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    headers.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CONTENT_SECURITY_POLICY),
    );
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    headers.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    response
}

/// `GET /v1/jobs/{id}/sheet`: the operator sheet of a planned job, pass by pass, and where each
/// course is on the knitting-map picture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SheetView {
    pub job_id: String,
    /// Machine profile the needle stream is for.
    pub machine: String,
    pub needle_count: u16,
    pub feeder_a: String,
    pub feeder_b: String,
    /// Every pass in knitting order, as `instructions.txt` gives it.
    pub passes: Vec<SheetEntry>,
    /// `None` when the plan has no `knitting_map.json`.
    pub map: Option<MapLayout>,
}

/// Where the courses are on `knitting_map.png` (one cell per stitch).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapLayout {
    pub wales: u32,
    pub courses: u32,
    /// Per course: its row on the picture, counted in cells from the top.
    pub rows: Vec<u32>,
    /// Per course: its first and last wale.
    pub wale_span: Vec<[u32; 2]>,
}

/// The part of `knitting_map.json` the layout needs (the stitches are skipped).
#[derive(Deserialize)]
struct MapHead {
    wales: u32,
    courses: u32,
    course_order: Vec<CourseRun>,
}

/// Reads at most `limit` bytes of `path`; `Ok(None)` when it does not exist.
fn read_bounded(job: &Job, path: &Path, limit: u64) -> Result<Option<Vec<u8>>, DaemonError> {
    let bad = |reason: String| DaemonError::BadPlanFile {
        id: job.id.clone(),
        path: path.to_path_buf(),
        reason,
    };
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(bad(format!("cannot open: {e}"))),
    };
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| bad(format!("cannot read: {e}")))?;
    if bytes.len() as u64 > limit {
        return Err(bad(format!(
            "larger than the console's limit of {limit} bytes"
        )));
    }
    Ok(Some(bytes))
}

fn plan_file(job: &Job, name: &str) -> PathBuf {
    job.out_dir.join(name)
}

/// The sheet view of `job` (blocking file IO: call it off the async runtime).
pub fn sheet(job: &Job) -> Result<SheetView, DaemonError> {
    let path = plan_file(job, "needles.jsonl");
    let bytes =
        read_bounded(job, &path, MAX_STREAM_BYTES)?.ok_or_else(|| DaemonError::NoPlanFile {
            id: job.id.clone(),
            file: "needle stream",
            reason: format!(
                "{} does not exist (the job is {}, or its design does not target a Brother machine)",
                path.display(),
                job.state
            ),
        })?;
    let bad = |reason: String| DaemonError::BadPlanFile {
        id: job.id.clone(),
        path: path.clone(),
        reason,
    };
    let text = String::from_utf8(bytes).map_err(|_| bad("not UTF-8 text".into()))?;
    let stream = NeedleStream::from_jsonl(&text).map_err(|e| bad(e.to_string()))?;
    let (feeder_a, feeder_b) = stream
        .passes
        .first()
        .map(|p| (p.feeder_a.clone(), p.feeder_b.clone()))
        .unwrap_or_default();
    let passes = (0..stream.passes.len())
        .filter_map(|i| stream.sheet_entry(i))
        .collect();
    Ok(SheetView {
        job_id: job.id.clone(),
        machine: stream.header.machine.clone(),
        needle_count: stream.header.needle_count,
        feeder_a,
        feeder_b,
        passes,
        map: map_layout(job)?,
    })
}

fn map_layout(job: &Job) -> Result<Option<MapLayout>, DaemonError> {
    let path = plan_file(job, "knitting_map.json");
    let Some(bytes) = read_bounded(job, &path, MAX_MAP_BYTES)? else {
        return Ok(None);
    };
    let head: MapHead = serde_json::from_slice(&bytes).map_err(|e| DaemonError::BadPlanFile {
        id: job.id.clone(),
        path: path.clone(),
        reason: e.to_string(),
    })?;
    let mut wale_span = vec![[0, 0]; head.courses as usize];
    for run in &head.course_order {
        if let Some(span) = wale_span.get_mut(run.course as usize) {
            *span = [run.first_wale, run.last_wale];
        }
    }
    Ok(Some(MapLayout {
        wales: head.wales,
        courses: head.courses,
        rows: crate::render::picture_rows(head.courses, &head.course_order),
        wale_span,
    }))
}

/// `knitting_map.png` of `job` (blocking file IO).
pub fn map_picture(job: &Job) -> Result<Vec<u8>, DaemonError> {
    let path = plan_file(job, "knitting_map.png");
    read_bounded(job, &path, MAX_PICTURE_BYTES)?.ok_or_else(|| DaemonError::NoPlanFile {
        id: job.id.clone(),
        file: "knitting-map picture",
        reason: format!(
            "{} does not exist (the job is {})",
            path.display(),
            job.state
        ),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assets_are_complete_and_local() {
        for (name, text) in [
            ("index.html", INDEX_HTML),
            ("console.js", CONSOLE_JS),
            ("console.css", CONSOLE_CSS),
        ] {
            // Nothing is fetched from the internet at run time.
            assert!(!text.contains("http://"), "{name} links outside");
            assert!(!text.contains("https://"), "{name} links outside");
        }
        assert!(INDEX_HTML.contains("/console/console.js"));
        assert!(INDEX_HTML.contains("/console/console.css"));
        let openapi: serde_json::Value = serde_json::from_str(OPENAPI_JSON).unwrap();
        assert!(openapi["paths"].is_object());
    }
}
