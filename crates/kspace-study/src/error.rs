//! The one error type of the study and of the pipelines it shares with
//! the command line and the page ([`StudyError`]).

use std::path::PathBuf;

use collision_polygon::CollisionError;
use kspace_sim::panda::SimError;
use kspace_sim::panda::judge::JudgeError;
use kspace_sim::panda::render::MeshError;
use kspace_types::container::ContainerError;
use kspace_types::{DeviceError, MetricError, TypesError};
use kspace_vision::VisionError;
use lazy_prm::PrmError;
use metric_image::ImageMetricError;
use metric_learned::LearnedError;
use sampler_dataset::DatasetError;
use servo_adaptive::ServoError;

/// Why a study, a simulated run or a rig run could not be carried out.
///
/// A trial that is carried out and fails (no path, a collision, a servo
/// that diverged) is not an error: it is a [`crate::RunFailure`] in the
/// trial's record. Each variant names what went wrong once; its source,
/// when it has one, says why (print with `{:#}` to see both).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StudyError {
    /// The settings ask for something the study cannot do (no seeds, too
    /// many workers, a search that does not apply to the metric).
    #[error("{0}")]
    Config(String),
    /// The inputs lack what this step needs (recorded joint angles, the
    /// model, a path with states, a detector that finds every keypoint).
    #[error("{0}")]
    Input(String),
    /// A keypoint detector that did not load or does not fit the camera.
    /// (The source names the file.)
    #[error("loading the keypoint detector")]
    Detector {
        /// The model file.
        path: PathBuf,
        /// Why it does not load or fit.
        #[source]
        source: VisionError,
    },
    /// A file that could not be written.
    #[error("cannot write {}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A planner error other than "no path" (a broken model, a bad
    /// roadmap): it fails the study loudly instead of counting as a
    /// planning failure.
    #[error("{what}")]
    Planning {
        /// The query: roadmap, start and goal.
        what: String,
        /// The planner's error.
        #[source]
        source: PrmError,
    },
    /// The simulated arm could not be placed at the start node.
    #[error("placing the simulated arm at the start node")]
    Place(#[source] SimError),
    /// The simulated soft arm could not be built (feature `softarm`).
    #[cfg(feature = "softarm")]
    #[error("building the simulated soft arm")]
    SoftArm(#[source] kspace_sim::softarm::SoftArmError),
    /// The simulated soft arm could not be placed at the start node's
    /// inputs (feature `softarm`).
    #[cfg(feature = "softarm")]
    #[error("placing the simulated soft arm at the start node")]
    PlaceSoftArm(#[source] DeviceError),
    /// The camera gave no frame.
    #[error("reading the camera")]
    Camera(#[source] DeviceError),
    /// A chart that could not be drawn.
    #[error("drawing the chart: {0}")]
    Chart(String),
    /// A run's CSV that could not be made.
    #[error("writing the run's CSV")]
    Csv(#[from] csv::Error),
    /// A worker thread ended without a result (it panicked).
    #[error("a run did not finish")]
    Unfinished,
    /// A dataset that does not load or fit.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// The learned metric: a model that does not load or run.
    #[error(transparent)]
    Learned(#[from] LearnedError),
    /// The image-space metric.
    #[error(transparent)]
    ImageMetric(#[from] ImageMetricError),
    /// A metric that could not measure a pair of states.
    #[error(transparent)]
    Metric(#[from] MetricError),
    /// The renderer's meshes.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// Building or loading a roadmap.
    #[error(transparent)]
    Planner(#[from] PrmError),
    /// A scene or a collision check.
    #[error(transparent)]
    Collision(#[from] CollisionError),
    /// The simulator.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The 3-D judge's set-up.
    #[error(transparent)]
    Judge(#[from] JudgeError),
    /// The detector or the tracker.
    #[error(transparent)]
    Vision(#[from] VisionError),
    /// The servo's settings.
    #[error(transparent)]
    Servo(#[from] ServoError),
    /// A robot or camera.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// A state, a vector or a setting out of range.
    #[error(transparent)]
    Types(#[from] TypesError),
    /// A file in the project's container format.
    #[error(transparent)]
    Container(#[from] ContainerError),
}

/// The study's results.
pub type Result<T, E = StudyError> = std::result::Result<T, E>;
