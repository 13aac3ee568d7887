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

/// The simulated Panda (its planar joints 2, 4 and 6 commanded) with a
/// simulated RealSense-like camera (640x480) and keypoint tracker.
#[pyclass(module = "kspace.sim", frozen)]
pub struct Panda {
    inner: Mutex<SimPanda>,
}

impl Panda {
    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, SimPanda>> {
        self.inner
            .lock()
            .map_err(|_| err("the simulator's lock is poisoned"))
    }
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
            inner: Mutex::new(sim),
        })
    }

    /// Commanded joints.
    #[getter]
    fn n_joints(&self) -> PyResult<usize> {
        Ok(self.lock()?.n_joints())
    }

    /// Keypoints its camera tracks.
    #[getter]
    fn n_keypoints(&self) -> PyResult<usize> {
        Ok(KeypointCamera::n_keypoints(&*self.lock()?))
    }

    /// Seconds on its clock.
    #[getter]
    fn time_secs(&self) -> PyResult<f64> {
        Ok(self.lock()?.ground_truth().t_secs)
    }

    /// The largest |velocity| of each commanded joint, rad/s.
    fn limits(&self) -> PyResult<Vec<f64>> {
        Ok(self.lock()?.velocity_limits_rad_s())
    }

    /// Sets the velocity target, rad/s, its 1 kHz loop tracks.
    fn send(&self, qdot: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut sim = self.lock()?;
        let qdot = vector_from_py(qdot, Some(sim.n_joints()), "qdot")?;
        sim.set_velocity_target(&qdot)
            .map_err(|e| robot_error(e.to_string()))
    }

    /// Runs its loop for `dt` seconds.
    fn advance(&self, py: Python<'_>, dt: f64) -> PyResult<()> {
        py.detach(|| {
            self.lock()?
                .advance(dt)
                .map_err(|e| robot_error(e.to_string()))
        })
    }

    /// Brings the arm to rest within its limits.
    fn stop(&self, py: Python<'_>) -> PyResult<()> {
        py.detach(|| self.lock()?.stop().map_err(|e| robot_error(e.to_string())))
    }

    /// The keypoints its camera sees now, `(n_keypoints, 2)` pixels, NaN
    /// rows for those it missed: the camera side of the protocol.
    fn __call__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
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

    /// The commanded joints' true angles, rad: ground truth, for
    /// benchmarks and scoring only (the planner and the servo never read
    /// it).
    fn true_joints(&self) -> PyResult<Vec<f64>> {
        Ok(self.lock()?.ground_truth().moving_q_rad)
    }

    /// The commanded joints' true velocities, rad/s (ground truth).
    fn true_velocities(&self) -> PyResult<Vec<f64>> {
        Ok(self.lock()?.ground_truth().moving_qdot_rad_s)
    }

    /// Places the commanded joints at `q` (rad), at rest: benchmark set-up
    /// only.
    fn set_joints(&self, q: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut sim = self.lock()?;
        let q = vector_from_py(q, Some(sim.n_joints()), "q")?;
        sim.set_moving_joints(&q).map_err(err)
    }

    /// The collection sweep's range of each commanded joint, rad: each
    /// joint's range less a margin at both ends.
    fn sweep_ranges(&self) -> PyResult<Vec<(f64, f64)>> {
        let joints = self.lock()?.joint_ids();
        Ok(kspace_sim::panda::sweep_ranges(&joints)
            .into_iter()
            .map(|r| (r[0], r[1]))
            .collect())
    }

    fn __repr__(&self) -> PyResult<String> {
        let sim = self.lock()?;
        Ok(format!(
            "Panda(joints {:?}, {} keypoints, t = {:.3} s)",
            sim.joint_ids().iter().map(|j| j + 1).collect::<Vec<_>>(),
            KeypointCamera::n_keypoints(&*sim),
            sim.ground_truth().t_secs
        ))
    }
}
