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
//! [`app::App`] is the state behind the API, usable without HTTP.

pub mod api;
pub mod app;
mod http;
pub mod rig;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};

pub use app::{App, Devices, GoalPick, LoadedRoadmap, UiError, WorldConfig};
use kspace_types::Interrupt;
pub use rig::{Motion, RigConfig, RigDevices};

/// A bound, not yet serving, page server.
pub struct Server {
    app: Arc<App>,
    listener: std::net::TcpListener,
}

impl Server {
    /// Binds `addr` (port 0 picks a free port) for `app`.
    ///
    /// # Errors
    /// When the address cannot be bound (in use, not local).
    pub fn bind(app: App, addr: SocketAddr) -> Result<Self> {
        let listener = std::net::TcpListener::bind(addr)
            .with_context(|| format!("cannot listen on {addr}"))?;
        listener.set_nonblocking(true)?;
        Ok(Self {
            app: Arc::new(app),
            listener,
        })
    }

    /// The address it listens on.
    ///
    /// # Errors
    /// When the socket has none (never, once bound).
    pub fn addr(&self) -> Result<SocketAddr> {
        Ok(self.listener.local_addr()?)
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
            .context("cannot start the server's runtime")?;
        let app = Arc::clone(&self.app);
        let stop = shutdown.clone();
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::from_std(self.listener)?;
            let router = http::router(Arc::clone(&self.app));
            let wait = async move {
                while !stop.is_triggered() {
                    tokio::time::sleep(Duration::from_millis(50)).await;
                }
            };
            tokio::select! {
                served = axum::serve(listener, router) => served.context("the server failed"),
                () = wait => Ok(()),
            }
        })?;
        // Dropping the runtime closes every page's connection.
        drop(rt);
        if !app.shutdown(Duration::from_secs(10)) {
            anyhow::bail!("the run did not come to rest within 10 s of the shutdown");
        }
        Ok(())
    }
}

/// The README's examples, compiled and run as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
