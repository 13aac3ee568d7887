//! The routes: the page's three files and the JSON API over [`App`].
//!
//! | route | what |
//! |---|---|
//! | `GET /` | the page |
//! | `GET /api/events` | server-sent events: `hello` first, then `status`, `step`, `run_start`, `run_end`, `scene`, `goal`, `plan`, `moved` |
//! | `GET /api/info` | image size, roadmaps, coverage |
//! | `GET /api/state` | observed keypoints, goal, plan, run, last run |
//! | `GET /api/robot` | the joint velocities: the simulator's true ones (ground truth), a rig's last commanded ones |
//! | `GET /api/frame.jpg` | the camera frame now |
//! | `GET /api/observed` | the observed keypoints alone (a live camera's page polls it) |
//! | `GET`, `PUT /api/scene` | the scene JSON (PUT validates, applies and saves) |
//! | `POST /api/scene/detect` | obstacles proposed from the frame |
//! | `POST /api/goal` | `{"x": .., "y": ..}` or `{"node": ..}` |
//! | `POST /api/place` | `{"node": ..}`: the simulated arm placed there (refused on a rig) |
//! | `POST /api/plan` | `{"roadmap": i}` |
//! | `POST /api/run/confirm` | a real arm's run confirmed once, for this page and plan |
//! | `POST /api/run`, `POST /api/stop` | start (`{"confirm": CONFIRMATION}` for a real robot), stop |
//! | `POST /api/control` | take control when no page has it |
//! | `GET /api/run/log.csv`, `GET /api/run/result.json` | the last run |
//!
//! Every request must name this server in its `Host` (a loopback name, or
//! the address it is bound to) and, when it has an `Origin`, come from its
//! own page. Every `/api/` request carries the session token (header
//! `x-kspace-token`, or `?token=` where a header cannot go: the event
//! stream, frames, downloads), and every `POST` and `PUT` a JSON body
//! (`content-type: application/json`). Changes need the controlling
//! page's secret id in the `x-client` header. An error is `{"error":
//! "..."}` with a 400, 401, 403, 409, 413, 415, 422, 429 or 500 status.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::Stream;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast::error::RecvError;

use crate::api::ErrorAnswer;
use crate::app::{App, GoalPick, UiError};
use crate::security::{Hosts, same_secret};

const INDEX: &str = include_str!("../assets/index.html");
const SCRIPT: &str = include_str!("../assets/app.js");
const STYLE: &str = include_str!("../assets/style.css");

/// Request bodies larger than this are refused, the scene's aside.
const MAX_BODY_BYTES: usize = 64 << 10;

/// A scene's body may be as large as a scene file (one at the collision
/// crate's limits, 1,024 polygons of 1,024 corners, is about 40 MB of
/// pretty JSON).
const MAX_SCENE_BYTES: usize = kspace_types::input::limits::SCENE_BYTES as usize;

/// What every request is checked against: the session token and the
/// names this server answers to.
#[derive(Clone)]
pub struct Gate {
    /// The session token.
    pub token: Arc<str>,
    /// The `Host` names (and `Origin`s) accepted.
    pub hosts: Hosts,
}

pub fn router(app: Arc<App>, gate: Gate) -> Router {
    Router::new()
        .route(
            "/",
            get(|| async { page(INDEX, "text/html; charset=utf-8") }),
        )
        .route(
            "/app.js",
            get(|| async { page(SCRIPT, "text/javascript; charset=utf-8") }),
        )
        .route(
            "/style.css",
            get(|| async { page(STYLE, "text/css; charset=utf-8") }),
        )
        .route("/api/events", get(events))
        .route(
            "/api/info",
            get(|State(a): State<Arc<App>>| async move { json_ok(a.info()) }),
        )
        .route(
            "/api/state",
            get(|State(a): State<Arc<App>>| async move { json_ok(a.state()) }),
        )
        .route(
            "/api/robot",
            get(|State(a): State<Arc<App>>| async move { json_ok(a.robot()) }),
        )
        .route("/api/frame.jpg", get(frame))
        .route("/api/observed", get(observed))
        .route(
            "/api/scene",
            get(get_scene)
                .put(put_scene)
                .layer(DefaultBodyLimit::max(MAX_SCENE_BYTES)),
        )
        .route("/api/scene/detect", post(detect))
        .route("/api/goal", post(goal))
        .route("/api/place", post(place))
        .route("/api/plan", post(plan))
        .route("/api/run", post(run))
        .route("/api/run/confirm", post(confirm))
        .route(
            "/api/stop",
            post(|State(a): State<Arc<App>>| async move { json_ok(a.stop()) }),
        )
        .route("/api/control", post(control))
        .route("/api/run/log.csv", get(log_csv))
        .route("/api/run/result.json", get(result_json))
        .layer(DefaultBodyLimit::max(MAX_BODY_BYTES))
        .layer(axum::middleware::from_fn_with_state(gate, guard))
        .with_state(app)
}

/// Refuses, before any route sees it, a request that names another host
/// (DNS rebinding), comes from another site's page, lacks the session
/// token (any `/api/` route) or sends a body that is not JSON.
async fn guard(State(gate): State<Gate>, req: Request, next: Next) -> Response {
    let h = req.headers();
    let host = h
        .get(header::HOST)
        .and_then(|v| v.to_str().ok())
        .unwrap_or_default();
    if !gate.hosts.allows(host) {
        return refuse(
            StatusCode::FORBIDDEN,
            format!(
                "this server answers to localhost and the address it is bound to, not to the host {host:?}"
            ),
        );
    }
    if let Some(origin) = h.get(header::ORIGIN) {
        let origin = origin.to_str().unwrap_or_default();
        if !gate.hosts.allows_origin(origin) {
            return refuse(
                StatusCode::FORBIDDEN,
                format!("requests from another site's page ({origin:?}) are refused"),
            );
        }
    }
    if req.uri().path().starts_with("/api/") {
        if !has_token(&req, &gate.token) {
            return refuse(
                StatusCode::UNAUTHORIZED,
                "missing or wrong session token: open the address the server printed (it ends in ?token=...)".into(),
            );
        }
        let writes = [Method::POST, Method::PUT, Method::PATCH, Method::DELETE];
        if writes.contains(req.method()) && !is_json(req.headers()) {
            return refuse(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "request bodies must be JSON (content-type: application/json)".into(),
            );
        }
    }
    // The body must arrive in time: a client that declares more than it
    // sends holds nothing for long.
    let (parts, body) = req.into_parts();
    let limit = if parts.uri.path() == "/api/scene" {
        MAX_SCENE_BYTES
    } else {
        MAX_BODY_BYTES
    };
    let bytes = match tokio::time::timeout(BODY_TIMEOUT, axum::body::to_bytes(body, limit)).await {
        Ok(Ok(bytes)) => bytes,
        Ok(Err(_)) => {
            return refuse(
                StatusCode::PAYLOAD_TOO_LARGE,
                format!(
                    "the request body is over the {limit} bytes this route takes, or broke off"
                ),
            );
        }
        Err(_) => {
            return refuse(
                StatusCode::REQUEST_TIMEOUT,
                format!(
                    "the request body did not arrive within {} s",
                    BODY_TIMEOUT.as_secs()
                ),
            );
        }
    };
    next.run(Request::from_parts(parts, axum::body::Body::from(bytes)))
        .await
}

/// How long a request's body may take to arrive.
pub const BODY_TIMEOUT: Duration = Duration::from_secs(5);

/// The session token, in the `x-kspace-token` header or a `token` query
/// parameter.
fn has_token(req: &Request, token: &str) -> bool {
    let header = req
        .headers()
        .get("x-kspace-token")
        .and_then(|v| v.to_str().ok());
    let query = req
        .uri()
        .query()
        .and_then(|q| q.split('&').find_map(|kv| kv.strip_prefix("token=")));
    header.or(query).is_some_and(|t| same_secret(t, token))
}

fn is_json(h: &HeaderMap) -> bool {
    h.get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split(';').next())
        .is_some_and(|v| v.trim().eq_ignore_ascii_case("application/json"))
}

fn refuse(status: StatusCode, error: String) -> Response {
    (status, axum::Json(ErrorAnswer { error })).into_response()
}

fn page(body: &'static str, kind: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CACHE_CONTROL, "no-store"),
        ],
        body,
    )
        .into_response()
}

fn json_ok<T: Serialize>(v: T) -> Response {
    (StatusCode::OK, axum::Json(v)).into_response()
}

fn error(e: &UiError) -> Response {
    let status = match e {
        UiError::BadInput(_) => StatusCode::BAD_REQUEST,
        UiError::Refused(_) => StatusCode::UNPROCESSABLE_ENTITY,
        UiError::Conflict(_) => StatusCode::CONFLICT,
        UiError::TooMany(_) => StatusCode::TOO_MANY_REQUESTS,
        UiError::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
    };
    let answer = ErrorAnswer {
        error: e.message().to_owned(),
    };
    (status, axum::Json(answer)).into_response()
}

fn reply<T: Serialize>(r: Result<T, UiError>) -> Response {
    r.map_or_else(|e| error(&e), json_ok)
}

/// The page's secret id, from the `x-client` header.
fn client(h: &HeaderMap) -> Option<String> {
    h.get("x-client")?
        .to_str()
        .ok()
        .filter(|s| !s.is_empty() && s.len() <= 64)
        .map(str::to_owned)
}

/// A JSON body, with the parser's words on failure.
fn body<T: DeserializeOwned>(text: &str) -> Result<T, UiError> {
    serde_json::from_str(text).map_err(|e| UiError::BadInput(format!("malformed request: {e}")))
}

/// Runs blocking work (rendering, planning) off the server's threads.
async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> Result<T, UiError> + Send + 'static,
) -> Result<T, UiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| UiError::Internal(format!("the worker failed: {e}")))?
}

/// Leaves the page's seat when its event stream ends (page closed,
/// connection lost): a controlling page's run stops.
struct Seat {
    app: Arc<App>,
    id: String,
}

impl Drop for Seat {
    fn drop(&mut self) {
        self.app.leave(&self.id);
    }
}

async fn events(State(app): State<Arc<App>>) -> Response {
    match open_events(&app) {
        Ok(stream) => stream.into_response(),
        Err(e) => error(&e),
    }
}

fn open_events(
    app: &Arc<App>,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>> + use<>>, UiError> {
    let rx = app.subscribe();
    let (id, hello) = app.join()?;
    let seat = Seat {
        app: Arc::clone(app),
        id,
    };
    let stream = futures_util::stream::unfold(
        (
            Some(serde_json::to_string(&hello).unwrap_or_default()),
            rx,
            seat,
        ),
        |(first, mut rx, seat)| async move {
            if let Some(h) = first {
                return Some((Ok(Event::default().data(h)), (None, rx, seat)));
            }
            loop {
                match rx.recv().await {
                    Ok(msg) => {
                        return Some((Ok(Event::default().data(&*msg)), (None, rx, seat)));
                    }
                    Err(RecvError::Lagged(_)) => {}
                    Err(RecvError::Closed) => return None,
                }
            }
        },
    );
    // The keep-alive's writes are what notice a page that went away.
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_millis(500))))
}

async fn frame(State(app): State<Arc<App>>) -> Response {
    match blocking(move || app.frame_jpeg()).await {
        Ok(jpeg) => (
            [
                (header::CONTENT_TYPE, "image/jpeg"),
                (header::CACHE_CONTROL, "no-store"),
            ],
            jpeg,
        )
            .into_response(),
        Err(e) => error(&e),
    }
}

async fn observed(State(app): State<Arc<App>>) -> Response {
    json_ok(app.observed())
}

async fn get_scene(State(app): State<Arc<App>>) -> Response {
    (
        [(header::CONTENT_TYPE, "application/json")],
        app.scene().to_json(),
    )
        .into_response()
}

async fn put_scene(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(blocking(move || app.put_scene(id.as_deref(), &text)).await)
}

async fn detect(State(app): State<Arc<App>>) -> Response {
    reply(blocking(move || app.detect()).await)
}

async fn goal(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(body::<GoalPick>(&text).and_then(|p| app.set_goal(id.as_deref(), &p)))
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NodeBody {
    node: usize,
}

async fn place(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(
        blocking(move || {
            let b: NodeBody = body(&text)?;
            app.place(id.as_deref(), b.node)
        })
        .await,
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PlanBody {
    #[serde(default)]
    roadmap: usize,
}

async fn plan(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(
        blocking(move || {
            let b: PlanBody = if text.trim().is_empty() {
                PlanBody { roadmap: 0 }
            } else {
                body(&text)?
            };
            app.plan(id.as_deref(), b.roadmap)
        })
        .await,
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RunBody {
    /// The confirmation of a real robot's run (`POST /api/run/confirm`).
    #[serde(default)]
    confirm: Option<String>,
}

async fn run(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(
        blocking(move || {
            let b: RunBody = if text.trim().is_empty() {
                RunBody { confirm: None }
            } else {
                body(&text)?
            };
            app.start_run(id.as_deref(), b.confirm.as_deref())
        })
        .await,
    )
}

async fn confirm(State(app): State<Arc<App>>, h: HeaderMap) -> Response {
    reply(app.confirm_run(client(&h).as_deref()))
}

async fn control(State(app): State<Arc<App>>, h: HeaderMap) -> Response {
    match client(&h) {
        Some(id) => reply(app.take_control(Some(&id))),
        None => error(&UiError::BadInput(
            "the x-client header names no page".into(),
        )),
    }
}

fn download(bytes: Vec<u8>, kind: &'static str, name: &'static str) -> Response {
    (
        [
            (header::CONTENT_TYPE, kind),
            (header::CONTENT_DISPOSITION, name),
        ],
        bytes,
    )
        .into_response()
}

async fn log_csv(State(app): State<Arc<App>>) -> Response {
    match app.last_run() {
        Ok(f) => download(f.csv, "text/csv", "attachment; filename=\"run.csv\""),
        Err(e) => error(&e),
    }
}

async fn result_json(State(app): State<Arc<App>>) -> Response {
    match app.last_run() {
        Ok(f) => download(
            f.json,
            "application/json",
            "attachment; filename=\"run.json\"",
        ),
        Err(e) => error(&e),
    }
}
