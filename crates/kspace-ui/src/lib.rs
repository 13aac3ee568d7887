//! `kspace-ui`: a local web page to draw scenes on the camera image, plan
//! on image-space roadmaps and watch runs live, on the simulator or on a
//! camera and robot.
//!
//! [`Server`] serves one page (plain HTML and JavaScript, no build step,
//! embedded in the binary) and a small JSON API on localhost; live data
//! travel as server-sent events. The page shows the simulator's rendered
//! camera frame with the observed keypoints and the dataset's coverage;
//! draws and edits obstacles (rectangle, rotated rectangle, circle,
//! triangle, polygon) and their margins, and loads and saves the scene
//! JSON the CLI reads; proposes obstacles from the frame; picks the goal
//! by a click; plans on any loaded roadmap and draws the path and the
//! edges the lazy search checked; servos the simulated arm along the path
//! in real time with live plots of the keypoint error and the joint
//! velocities, and stops it at once from a button, or when the
//! controlling page closes or loses its connection.
//!
//! Beyond the simulator's exact keypoints ([`Devices`]), the page sees
//! through a keypoint detector: the simulator's rendered camera, or a
//! camera or recording on a [`rig`] (its devices on a worker thread of
//! their own), where a run rehearses (commands checked, never sent) or,
//! on a real arm, starts only once the user confirms it.
//!
//! One page controls the robot (the first to connect); every other page
//! watches and may take control when it is free. Any page may stop a run.
//!
//! The server answers only requests that carry its session token (printed
//! with its address, `http://127.0.0.1:8080/?token=...`), name it by a
//! loopback name or its bound address, come from its own page and send
//! JSON ([`security`], `docs/ui.md`).
//!
//! [`app::App`] is the state behind the API, usable without HTTP.

pub mod api;
pub mod app;
pub mod error;
mod http;
pub mod rig;
pub mod security;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

pub use app::{App, Devices, GoalPick, LoadedRoadmap, UiError, WorldConfig};
pub use error::{PageError, Result};
use kspace_types::Interrupt;
pub use rig::{Motion, RigConfig, RigDevices};

/// A bound, not yet serving, page server.
pub struct Server {
    app: Arc<App>,
    listener: std::net::TcpListener,
    token: Arc<str>,
}

/// How long a connection may take to send a request's headers, and stay
/// idle between requests, before the server closes it.
pub const HEADER_TIMEOUT: Duration = Duration::from_secs(10);

/// Connections served at once; more are closed on arrival.
pub const MAX_CONNECTIONS: usize = 128;

impl Server {
    /// Binds `addr` (port 0 picks a free port) for `app`.
    ///
    /// # Errors
    /// When the address cannot be bound (in use, not local).
    pub fn bind(app: App, addr: SocketAddr) -> Result<Self> {
        let listener = std::net::TcpListener::bind(addr)
            .map_err(|source| PageError::Listen { addr, source })?;
        listener.set_nonblocking(true).map_err(PageError::Server)?;
        let token = security::secret().map_err(PageError::Token)?;
        Ok(Self {
            app: Arc::new(app),
            listener,
            token: Arc::from(token),
        })
    }

    /// The session token every API request must carry.
    pub fn token(&self) -> &str {
        &self.token
    }

    /// The page's address with the session token, for the user to open.
    ///
    /// # Errors
    /// When the socket has no address (never, once bound).
    pub fn url(&self) -> Result<String> {
        let addr = self.addr()?;
        let host = if addr.ip().is_unspecified() {
            "127.0.0.1".to_owned()
        } else if addr.is_ipv6() {
            format!("[{}]", addr.ip())
        } else {
            addr.ip().to_string()
        };
        Ok(format!(
            "http://{host}:{}/?token={}",
            addr.port(),
            self.token
        ))
    }

    /// The address it listens on.
    ///
    /// # Errors
    /// When the socket has none (never, once bound).
    pub fn addr(&self) -> Result<SocketAddr> {
        self.listener.local_addr().map_err(PageError::Server)
    }

    /// The state behind the page.
    pub fn app(&self) -> &Arc<App> {
        &self.app
    }

    /// Serves until `shutdown` is triggered (Ctrl-C), then stops any run
    /// (the arm brought to rest) before returning.
    ///
    /// # Errors
    /// When the server cannot start, or a run would not come to rest
    /// within 10 s of the shutdown.
    pub fn run(self, shutdown: &Interrupt) -> Result<()> {
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .map_err(PageError::Server)?;
        let app = Arc::clone(&self.app);
        let stop = shutdown.clone();
        let addr = self.addr()?;
        let gate = http::Gate {
            token: Arc::clone(&self.token),
            hosts: security::Hosts::new(addr.ip(), addr.port()),
        };
        rt.block_on(async move {
            let listener =
                tokio::net::TcpListener::from_std(self.listener).map_err(PageError::Server)?;
            let router = http::router(Arc::clone(&self.app), gate);
            let wait = async move {
                while !stop.is_triggered() {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            };
            tokio::select! {
                () = serve(listener, router) => Ok::<(), PageError>(()),
                () = wait => Ok(()),
            }
        })?;
        // Dropping the runtime closes every page's connection.
        drop(rt);
        if !app.shutdown(Duration::from_secs(10)) {
            return Err(PageError::NotAtRest);
        }
        Ok(())
    }
}

/// Accepts connections for ever: each on a task of its own, HTTP/1 with
/// [`HEADER_TIMEOUT`] for its headers and between its requests, at most
/// [`MAX_CONNECTIONS`] at once.
async fn serve(listener: tokio::net::TcpListener, router: axum::Router) {
    let slots = Arc::new(tokio::sync::Semaphore::new(MAX_CONNECTIONS));
    let service = hyper_util::service::TowerToHyperService::new(router);
    loop {
        let stream = match listener.accept().await {
            Ok((stream, _)) => stream,
            Err(e) => {
                // Out of descriptors, say: wait, then accept again.
                tracing::warn!("accepting a connection failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let Ok(slot) = Arc::clone(&slots).try_acquire_owned() else {
            tracing::warn!("{MAX_CONNECTIONS} connections are open: one more was closed");
            continue;
        };
        let service = service.clone();
        tokio::spawn(async move {
            let _slot = slot;
            let mut http = hyper::server::conn::http1::Builder::new();
            // A client that closes its sending side after its request
            // still gets its answer.
            http.timer(hyper_util::rt::TokioTimer::new())
                .half_close(true)
                .header_read_timeout(HEADER_TIMEOUT)
                .max_buf_size(64 << 10)
                .keep_alive(true);
            let io = hyper_util::rt::TokioIo::new(stream);
            if let Err(e) = http.serve_connection(io, service).await {
                tracing::debug!("a connection ended: {e}");
            }
        });
    }
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
