//! `kspace.sim.Panda`: the simulated Franka Panda and its camera, for users
//! without hardware. It speaks the Python robot protocol (`limits`, `send`,
//! `advance`, `stop`) and is its own camera (calling it returns the
//! keypoints seen now), so `kspace.run(plan, arm, arm)` drives it the way
//! it drives a robot written in Python.

use std::sync::Mutex;

use numpy::PyArray2;
use pyo3::prelude::*;

use kspace_sim::panda::{SimConfig, SimPanda, SimProfile};
use kspace_types::{KeypointCamera, VelocityRobot};

use crate::array::vector_from_py;
use crate::errors::{err, value_error};
use crate::rig::robot_error;

/// A simulated arm behind a lock, with the robot protocol's methods and
/// the camera's call that `Panda` and `SoftArm` share.
struct Sim<T>(Mutex<T>);

impl<T: VelocityRobot + KeypointCamera + Send> Sim<T> {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, T>> {
        self.0
            .lock()
            .map_err(|_| err("the simulator's lock is poisoned"))
    }

    fn n_joints(&self) -> PyResult<usize> {
        Ok(self.lock()?.n_joints())
    }

    fn n_keypoints(&self) -> PyResult<usize> {
        Ok(KeypointCamera::n_keypoints(&*self.lock()?))
    }

    fn limits(&self) -> PyResult<Vec<f64>> {
        Ok(self.lock()?.velocity_limits_rad_s())
    }

    fn send(&self, qdot: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut sim = self.lock()?;
        let qdot = vector_from_py(qdot, Some(sim.n_joints()), "qdot")?;
        sim.set_velocity_target(&qdot)
            .map_err(|e| robot_error(e.to_string()))
    }

    fn advance(&self, py: Python<'_>, dt: f64) -> PyResult<()> {
        py.detach(|| {
            self.lock()?
                .advance(dt)
                .map_err(|e| robot_error(e.to_string()))
        })
    }

    fn stop(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| self.lock()?.stop().map_err(|e| robot_error(e.to_string())))
    }

    /// What the camera sees now: `(n_keypoints, 2)` pixels, NaN rows for
    /// keypoints not seen.
    fn observe<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let obs = self
            .lock()?
            .capture()
            .map_err(|e| robot_error(e.to_string()))?;
        let rows: Vec<Vec<f64>> = obs
            .keypoints_px
            .iter()
            .map(|p| p.map_or(vec![f64::NAN, f64::NAN], |p| p.to_vec()))
            .collect();
        Ok(crate::array::rows_to_py(py, &rows, 2))
    }
}

/// The simulated Panda (its planar joints 2, 4 and 6 commanded) with a
/// simulated RealSense-like camera (640x480) and keypoint tracker.
#[pyclass(module = "kspace.sim", frozen)]
pub struct Panda {
    inner: Sim<SimPanda>,
}

#[pymethods]
impl Panda {
    /// A simulator in its initial pose. `profile` is `"ideal"`,
    /// `"limits"` (Franka's rate limits; the default) or `"paper"` (lag,
    /// camera delay, noise, dropouts); `seed` fixes its noise.
    #[new]
    #[pyo3(signature = (*, seed = 0, profile = "limits"))]
    fn new(seed: u64, profile: &str) -> PyResult<Self> {
        let profile: SimProfile = profile.parse().map_err(value_error)?;
        let config = profile.apply(SimConfig {
            seed,
            ..SimConfig::default()
        });
        let sim = SimPanda::new(config).map_err(err)?;
        Ok(Self {
            inner: Sim(Mutex::new(sim)),
        })
    }

    /// Commanded joints.
    #[getter]
    fn n_joints(&self) -> PyResult<usize> {
        self.inner.n_joints()
    }

    /// Keypoints its camera tracks.
    #[getter]
    fn n_keypoints(&self) -> PyResult<usize> {
        self.inner.n_keypoints()
    }

    /// Seconds on its clock.
    #[getter]
    fn time_secs(&self) -> PyResult<f64> {
        Ok(self.inner.lock()?.ground_truth().t_secs)
    }

    /// The largest |velocity| of each commanded joint, rad/s.
    fn limits(&self) -> PyResult<Vec<f64>> {
        self.inner.limits()
    }

    /// Sets the velocity target, rad/s, its 1 kHz loop tracks.
    fn send(&self, qdot: &Bound<'_, PyAny>) -> PyResult<()> {
        self.inner.send(qdot)
    }

    /// Runs its loop for `dt` seconds.
    fn advance(&self, py: Python<'_>, dt: f64) -> PyResult<()> {
        self.inner.advance(py, dt)
    }

    /// Brings the arm to rest within its limits.
    fn stop(&self, py: Python<'_>) -> PyResult<()> {
        self.inner.stop(py)
    }

    /// The keypoints its camera sees now, `(n_keypoints, 2)` pixels, NaN
    /// rows for those it missed: the camera side of the protocol.
    fn __call__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.inner.observe(py)
    }

    /// The commanded joints' true angles, rad: ground truth, for
    /// benchmarks and scoring only (the planner and the servo never read
    /// it).
    fn true_joints(&self) -> PyResult<Vec<f64>> {
        Ok(self.inner.lock()?.ground_truth().moving_q_rad)
    }

    /// The commanded joints' true velocities, rad/s (ground truth).
    fn true_velocities(&self) -> PyResult<Vec<f64>> {
        Ok(self.inner.lock()?.ground_truth().moving_qdot_rad_s)
    }

    /// Places the commanded joints at `q` (rad), at rest: benchmark set-up
    /// only.
    fn set_joints(&self, q: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut sim = self.inner.lock()?;
        let q = vector_from_py(q, Some(sim.n_joints()), "q")?;
        sim.set_moving_joints(&q).map_err(err)
    }

    /// The collection sweep's range of each commanded joint, rad: each
    /// joint's range less a margin at both ends.
    fn sweep_ranges(&self) -> PyResult<Vec<(f64, f64)>> {
        let joints = self.inner.lock()?.joint_ids();
        Ok(kspace_sim::panda::sweep_ranges(&joints)
            .into_iter()
            .map(|r| (r[0], r[1]))
            .collect())
    }

    fn __repr__(&self) -> PyResult<String> {
        let sim = self.inner.lock()?;
        Ok(format!(
            "Panda(joints {:?}, {} keypoints, t = {:.3} s)",
            sim.joint_ids().iter().map(|j| j + 1).collect::<Vec<_>>(),
            KeypointCamera::n_keypoints(&*sim),
            sim.ground_truth().t_secs
        ))
    }
}

/// The simulated soft continuum arm in MuJoCo: three tendon-driven
/// sections (each input a tendon displacement, m), no joint read-out, seen
/// through its markers by a 640x480 camera (calling it returns the markers
/// seen now). The arm of `docs/softarm.md`.
#[pyclass(module = "kspace.sim", frozen)]
pub struct SoftArm {
    inner: Sim<kspace_sim::softarm::SoftArm>,
}

#[pymethods]
impl SoftArm {
    /// A soft arm hanging at rest (inputs zero). `noise_px` is the
    /// markers' Gaussian pixel noise, drawn from `seed`.
    #[new]
    #[pyo3(signature = (*, seed = 0, noise_px = 0.0))]
    fn new(py: Python<'_>, seed: u64, noise_px: f64) -> PyResult<Self> {
        if !(noise_px.is_finite() && noise_px >= 0.0) {
            return Err(value_error(format!(
                "noise_px must be finite and non-negative, got {noise_px}"
            )));
        }
        let config = kspace_sim::softarm::SoftArmSimConfig {
            seed,
            noise_px,
            ..kspace_sim::softarm::SoftArmSimConfig::default()
        };
        let arm = py
            .detach(|| kspace_sim::softarm::SoftArm::new(config))
            .map_err(err)?;
        Ok(Self {
            inner: Sim(Mutex::new(arm)),
        })
    }

    /// Actuator inputs (one tendon a section).
    #[getter]
    fn n_joints(&self) -> PyResult<usize> {
        self.inner.n_joints()
    }

    /// Markers its camera tracks.
    #[getter]
    fn n_keypoints(&self) -> PyResult<usize> {
        self.inner.n_keypoints()
    }

    /// Seconds on its clock.
    #[getter]
    fn time_secs(&self) -> PyResult<f64> {
        Ok(self.inner.lock()?.time_secs())
    }

    /// The largest |rate| of each input, m/s.
    fn limits(&self) -> PyResult<Vec<f64>> {
        self.inner.limits()
    }

    /// Sets the inputs' rate target, m/s.
    fn send(&self, qdot: &Bound<'_, PyAny>) -> PyResult<()> {
        self.inner.send(qdot)
    }

    /// Runs the physics for `dt` seconds.
    fn advance(&self, py: Python<'_>, dt: f64) -> PyResult<()> {
        self.inner.advance(py, dt)
    }

    /// Brings the inputs to rest (the tube may still sway).
    fn stop(&self, py: Python<'_>) -> PyResult<()> {
        self.inner.stop(py)
    }

    /// The markers its camera sees now, `(n_keypoints, 2)` pixels, NaN
    /// rows for those out of view.
    fn __call__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        self.inner.observe(py)
    }

    /// The inputs as commanded, m: ground truth for benchmarks (the arm
    /// has no read-out; collection reckons them from the commands).
    fn true_inputs(&self) -> PyResult<Vec<f64>> {
        Ok(self.inner.lock()?.inputs_m().to_vec())
    }

    /// Places the inputs at `inputs` (m) at once and lets the arm settle
    /// for `settle_secs`: benchmark set-up only.
    #[pyo3(signature = (inputs, settle_secs = 2.0))]
    fn place(&self, py: Python<'_>, inputs: &Bound<'_, PyAny>, settle_secs: f64) -> PyResult<()> {
        let n = self.inner.lock()?.n_joints();
        let inputs = vector_from_py(inputs, Some(n), "inputs")?;
        py.detach(|| {
            self.inner
                .lock()?
                .place(&inputs, settle_secs)
                .map_err(|e| robot_error(e.to_string()))
        })
    }

    /// The collection sweep's range of each input, m: its range less a
    /// margin at both ends.
    fn sweep_ranges(&self) -> PyResult<Vec<(f64, f64)>> {
        let arm = self.inner.lock()?;
        Ok(
            kspace_sim::softarm::SoftArmCollect::sweep_ranges(arm.config())
                .into_iter()
                .map(|r| (r[0], r[1]))
                .collect(),
        )
    }

    /// The servo settings the soft arm's study uses (features: markers 2
    /// to 6; slow exploration; long edges densified), for `kspace.run`'s
    /// `servo=` (its `feature_keypoints` included).
    fn servo_settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        crate::data::to_python(py, &kspace_study::softarm_run::servo_config())
    }

    fn __repr__(&self) -> PyResult<String> {
        let arm = self.inner.lock()?;
        Ok(format!(
            "SoftArm({} sections, {} markers, t = {:.3} s)",
            arm.n_joints(),
            KeypointCamera::n_keypoints(&*arm),
            arm.time_secs()
        ))
    }
}
