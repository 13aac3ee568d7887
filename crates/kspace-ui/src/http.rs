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
//! | `POST /api/run`, `POST /api/stop` | start (`{"confirm": true}` for a real robot), stop |
//! | `POST /api/control` | take control when no page has it |
//! | `GET /api/run/log.csv`, `GET /api/run/result.json` | the last run |
//!
//! Changes need the controlling page's id in the `x-client` header; an
//! error is `{"error": "..."}` with a 400, 409, 422 or 500 status.

use std::convert::Infallible;
use std::sync::Arc;
use std::time::Duration;

use axum::Router;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use futures_util::Stream;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use tokio::sync::broadcast::error::RecvError;

use crate::api::ErrorAnswer;
use crate::app::{App, GoalPick, UiError};

const INDEX: &str = include_str!("../assets/index.html");
const SCRIPT: &str = include_str!("../assets/app.js");
const STYLE: &str = include_str!("../assets/style.css");

/// Bodies larger than this are refused (a scene at the collision crate's
/// limits is well under it).
const MAX_BODY_BYTES: usize = 8 << 20;

pub fn router(app: Arc<App>) -> Router {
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
        .route("/api/scene", get(get_scene).put(put_scene))
        .route("/api/scene/detect", post(detect))
        .route("/api/goal", post(goal))
        .route("/api/place", post(place))
        .route("/api/plan", post(plan))
        .route("/api/run", post(run))
        .route(
            "/api/stop",
            post(|State(a): State<Arc<App>>| async move { json_ok(a.stop()) }),
        )
        .route("/api/control", post(control))
        .route("/api/run/log.csv", get(log_csv))
        .route("/api/run/result.json", get(result_json))
        .layer(axum::extract::DefaultBodyLimit::max(MAX_BODY_BYTES))
        .with_state(app)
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

/// The page's id, from the `x-client` header.
fn client(h: &HeaderMap) -> Option<u64> {
    h.get("x-client")?.to_str().ok()?.parse().ok()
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
    id: u64,
}

impl Drop for Seat {
    fn drop(&mut self) {
        self.app.leave(self.id);
    }
}

async fn events(State(app): State<Arc<App>>) -> Sse<impl Stream<Item = Result<Event, Infallible>>> {
    let rx = app.subscribe();
    let (id, hello) = app.join();
    let seat = Seat {
        app: Arc::clone(&app),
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
    Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_millis(500)))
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
    reply(blocking(move || app.put_scene(id, &text)).await)
}

async fn detect(State(app): State<Arc<App>>) -> Response {
    reply(blocking(move || app.detect()).await)
}

async fn goal(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(body::<GoalPick>(&text).and_then(|p| app.set_goal(id, &p)))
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
            app.place(id, b.node)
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
            app.plan(id, b.roadmap)
        })
        .await,
    )
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RunBody {
    /// The user confirmed a run of a real robot.
    #[serde(default)]
    confirm: bool,
}

async fn run(State(app): State<Arc<App>>, h: HeaderMap, text: String) -> Response {
    let id = client(&h);
    reply(
        blocking(move || {
            let b: RunBody = if text.trim().is_empty() {
                RunBody { confirm: false }
            } else {
                body(&text)?
            };
            app.start_run(id, b.confirm)
        })
        .await,
    )
}

async fn control(State(app): State<Arc<App>>, h: HeaderMap) -> Response {
    match client(&h) {
        Some(id) => reply(app.take_control(id)),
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
