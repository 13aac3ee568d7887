//! `kspace.run`: servoing a robot written in Python along a path.

use numpy::{PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use kspace_study::RunFailure;
use kspace_types::ImageState;
use servo_adaptive::{RunLog, ServoConfig, ServoError, StepLog};

use crate::array::{rows_to_py, states_to_py};
use crate::errors::{err, value_error};
use crate::plan::Plan;
use crate::rig::{PyRig, keep_first};

/// How a run ended, and every control step.
#[pyclass(module = "kspace", frozen)]
pub struct RunResult {
    /// Every waypoint, the goal included, reached with no failure.
    #[pyo3(get)]
    pub success: bool,
    /// Why not, as one sentence; `None` on success.
    #[pyo3(get)]
    pub failure: Option<String>,
    /// The failure's kind without its numbers ("diverged at waypoint #",
    /// "lost tracking of keypoints", "goal not reached"), for counting.
    #[pyo3(get)]
    pub failure_kind: Option<String>,
    /// Waypoints reached.
    #[pyo3(get)]
    pub waypoints_reached: usize,
    /// Waypoints on the path.
    #[pyo3(get)]
    pub waypoints: usize,
    /// The norm of the feature error at the last step that measured one,
    /// pixels (NaN when none did).
    #[pyo3(get)]
    pub final_error_px: f64,
    /// Control periods the arm was held still (keypoints missing).
    #[pyo3(get)]
    pub held_frames: usize,
    log: RunLog,
    n_joints: usize,
}

#[pymethods]
impl RunResult {
    /// Each step's time since the run started, seconds, `(n_steps,)`.
    #[getter]
    fn times<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.log.steps.iter().map(|s| s.t_secs).collect())
    }

    /// Each step's feature error norm, pixels, `(n_steps,)`.
    #[getter]
    fn errors_px<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_vec(py, self.log.steps.iter().map(|s| s.error_px).collect())
    }

    /// Each step's commanded velocities, `(n_steps, n_joints)`.
    #[getter]
    fn commands<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows: Vec<Vec<f64>> = self
            .log
            .steps
            .iter()
            .map(|s| s.qdot_rad_s.clone())
            .collect();
        rows_to_py(py, &rows, self.n_joints)
    }

    /// Each step's observed image state, `(n_steps, n_keypoints, 2)`.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let refs: Vec<&ImageState> = self.log.steps.iter().map(|s| &s.state).collect();
        let n = refs.first().map_or(0, |s| s.n_keypoints());
        states_to_py(py, &refs, n)
    }

    /// Each step's target waypoint (`None` while the Jacobian is first
    /// estimated).
    #[getter]
    fn waypoint_of_step(&self) -> Vec<Option<usize>> {
        self.log.steps.iter().map(|s| s.waypoint).collect()
    }

    fn __bool__(&self) -> bool {
        self.success
    }

    fn __repr__(&self) -> String {
        match &self.failure {
            None => format!(
                "RunResult(success, {} waypoints, {} steps, final error {:.2} px)",
                self.waypoints,
                self.log.steps.len(),
                self.final_error_px
            ),
            Some(f) => format!(
                "RunResult(failed: {f}; {} of {} waypoints, {} steps)",
                self.waypoints_reached,
                self.waypoints,
                self.log.steps.len()
            ),
        }
    }
}

/// `ServoConfig::default()` with the keys of `overrides` (any of its
/// fields, `docs/formats.md`) put in.
fn servo_config(py: Python<'_>, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<ServoConfig> {
    let mut value = serde_json::to_value(ServoConfig::default()).map_err(err)?;
    if let Some(d) = overrides {
        let text: String = py.import("json")?.call_method1("dumps", (d,))?.extract()?;
        let given: serde_json::Map<String, serde_json::Value> =
            serde_json::from_str(&text).map_err(|e| value_error(format!("servo: {e}")))?;
        let fields = value
            .as_object_mut()
            .expect("ServoConfig serialises as an object");
        for (key, v) in given {
            if !fields.contains_key(&key) {
                let mut known: Vec<_> = fields.keys().cloned().collect();
                known.sort();
                return Err(value_error(format!(
                    "servo: unknown setting {key:?} (known: {})",
                    known.join(", ")
                )));
            }
            fields.insert(key, v);
        }
    }
    serde_json::from_value(value).map_err(|e| value_error(format!("servo: {e}")))
}

/// Follows `path` (a `Plan`, or an `(n_waypoints, n_keypoints, 2)` array
/// of image states) with adaptive visual servoing on `robot`, seen by
/// `camera`: the Jacobian is estimated online, no model needed.
///
/// `robot` and `camera` follow the protocol of `kspace.rig` (a robot with
/// `limits()`, `send(qdot)`, `stop()` and perhaps `advance(dt)`; a camera
/// callable returning `(n_keypoints, 2)` pixels, NaN where unseen).
/// `feature_keypoints` picks the keypoints the servo drives (default:
/// `servo`'s `feature_keypoints` if it names them, else all); `servo`
/// overrides any controller setting (`{"rate_hz": 15}`).
/// `on_step(t_secs, waypoint, error_px)` is called after every step.
///
/// The robot is stopped on every exit path. A Python exception from the
/// robot, the camera or `on_step`, and Ctrl-C, are raised once it is; a
/// servo failure (divergence, lost tracking, a time-out) is returned in
/// the result.
#[pyfunction]
#[pyo3(signature = (path, robot, camera, *, feature_keypoints = None, servo = None, watchdog_secs = 1.0, image_size = (640, 480), on_step = None))]
#[allow(clippy::too_many_arguments)]
pub fn run(
    py: Python<'_>,
    path: &Bound<'_, PyAny>,
    robot: Py<PyAny>,
    camera: Py<PyAny>,
    feature_keypoints: Option<Vec<usize>>,
    servo: Option<&Bound<'_, PyDict>>,
    watchdog_secs: Option<f64>,
    image_size: (u32, u32),
    on_step: Option<Py<PyAny>>,
) -> PyResult<RunResult> {
    let states: Vec<ImageState> = match path.cast::<Plan>() {
        Ok(p) => p.get().image_states().to_vec(),
        Err(_) => {
            let samples = crate::plan::states_of(path)?;
            samples.into_iter().map(|s| s.image).collect()
        }
    };
    let Some(first) = states.first() else {
        return Err(value_error("the path is empty"));
    };
    let n_keypoints = first.n_keypoints();
    let servo_names_features = match servo {
        Some(d) => d.contains("feature_keypoints")?,
        None => false,
    };
    let mut cfg = servo_config(py, servo)?;
    match feature_keypoints {
        Some(f) => cfg.feature_keypoints = f,
        // `servo`'s own list stands; else every keypoint.
        None if servo_names_features => {}
        None => cfg.feature_keypoints = (0..n_keypoints).collect(),
    }
    if let Some(&k) = cfg.feature_keypoints.iter().find(|&&k| k >= n_keypoints) {
        return Err(value_error(format!(
            "feature keypoint {k} does not exist: the path's states have {n_keypoints}"
        )));
    }
    let mut rig = PyRig::new(py, robot, camera, image_size, watchdog_secs)?;
    if kspace_types::KeypointCamera::n_keypoints(&rig) != n_keypoints {
        rig.finish(py)?;
        return Err(value_error(format!(
            "the camera sees {} keypoints, the path's states have {n_keypoints}",
            kspace_types::KeypointCamera::n_keypoints(&rig)
        )));
    }
    let n_joints = kspace_types::VelocityRobot::n_joints(&rig);
    let pending = rig.pending();
    let result = py.detach(|| {
        servo_adaptive::follow_path(&mut rig, &states, &cfg, |s: &StepLog, _| {
            if pending.lock().is_ok_and(|p| p.is_some()) {
                return Err(ServoError::Interrupted);
            }
            if let Some(cb) = &on_step
                && let Err(e) =
                    Python::attach(|py| cb.call1(py, (s.t_secs, s.waypoint, s.error_px)))
            {
                keep_first(&pending, e);
                return Err(ServoError::Halted("on_step raised".into()));
            }
            Ok(())
        })
    });
    // The robot is at rest now (the servo stops it on every exit); a
    // Python exception met on the way is raised here.
    rig.finish(py)?;
    let (log, failure) = match result {
        Ok(log) => (log, None),
        Err(f) => (f.log, Some(RunFailure::of_servo(f.error, None))),
    };
    let failure = failure.or_else(|| (!log.succeeded()).then_some(RunFailure::GoalNotReached));
    Ok(RunResult {
        success: failure.is_none(),
        failure: failure.as_ref().map(ToString::to_string),
        failure_kind: failure.as_ref().map(RunFailure::kind),
        waypoints_reached: log.reached_secs.len(),
        waypoints: log.n_waypoints,
        final_error_px: log.final_error_px(),
        held_frames: log.held_frames,
        log,
        n_joints,
    })
}
