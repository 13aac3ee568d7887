//! The error type of the page's set-up and of its runs ([`PageError`]).
//! A request's answer is a [`crate::UiError`], with its HTTP status.

use std::net::SocketAddr;

use kspace_study::StudyError;
use kspace_types::{BoxError, DeviceError};

/// Why the page could not be set up or served, or a run on a rig ended
/// without its outcome.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PageError {
    /// The roadmaps, the scene, the camera and the world do not fit
    /// together (keypoint counts, image sizes, a start node).
    #[error("{0}")]
    Setup(String),
    /// The address could not be bound.
    #[error("cannot listen on {addr}")]
    Listen {
        /// The address.
        addr: SocketAddr,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The server's socket or runtime failed.
    #[error("the server: {0}")]
    Server(#[source] std::io::Error),
    /// No session token could be made (the system's randomness failed).
    #[error("making the session token: {0}")]
    Token(String),
    /// A run would not come to rest within 10 s of the shutdown.
    #[error("the run did not come to rest within 10 s of the shutdown")]
    NotAtRest,
    /// The rig's devices did not open.
    #[error("opening {robot} and {camera}")]
    Open {
        /// The robot's name.
        robot: String,
        /// The camera's name.
        camera: String,
        /// The opener's error.
        #[source]
        source: BoxError,
    },
    /// The rig's thread ended before it said whether the devices opened.
    #[error("the rig's thread ended while opening the devices")]
    RigThread,
    /// The run panicked (the robot was stopped).
    #[error("the run panicked: {0}")]
    Panicked(String),
    /// The robot did not stop after the run.
    #[error("stopping the robot failed")]
    Stop(#[source] DeviceError),
    /// The run failed, and stopping the robot after it failed too.
    #[error("{run} (and stopping the robot failed too: {stop})")]
    RunAndStop {
        /// The run's error.
        run: Box<PageError>,
        /// The stop's error.
        stop: DeviceError,
    },
    /// The study's pipelines: a run, the detector, the simulator.
    #[error(transparent)]
    Study(#[from] StudyError),
    /// A robot or camera.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The simulator.
    #[error(transparent)]
    Sim(#[from] kspace_sim::panda::SimError),
    /// The renderer's meshes.
    #[error(transparent)]
    Mesh(#[from] kspace_sim::panda::render::MeshError),
    /// The detector or the tracker.
    #[error(transparent)]
    Vision(#[from] kspace_vision::VisionError),
}

/// The page's results.
pub type Result<T, E = PageError> = std::result::Result<T, E>;
