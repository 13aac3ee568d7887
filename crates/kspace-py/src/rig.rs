//! A robot and a camera written in Python, behind the Rust safety layer.
//!
//! The robot is any object with `limits()` (the largest |velocity| of each
//! actuator, rad/s or the actuator's own unit a second), `send(qdot)` (the
//! velocity target its loop tracks from now on) and `stop()` (bring the arm
//! to rest), and optionally `advance(dt)` (let `dt` seconds pass on its
//! clock: a simulator steps, and without it the caller sleeps). The camera
//! is a callable returning the keypoints seen now: an `(n_keypoints, 2)`
//! array of pixels, NaN rows for keypoints not seen, or `None` when nothing
//! was seen.
//!
//! The safety layer: every target is checked against the robot's limits
//! (length, finite, within limits) before it reaches Python; a Python
//! exception, a protocol error or Ctrl-C ends the work with the robot told
//! to stop; and a watchdog thread tells the robot to stop when no call has
//! reached it for `watchdog_secs` of wall time (a camera or a callback
//! that hangs while the arm moves).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use numpy::{PyArray2, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use kspace_types::{DeviceError, JointLimits, KeypointCamera, Observation, VelocityRobot};

use crate::errors::{RobotError, value_error};

/// A Python exception (or Ctrl-C) waiting to be raised once the robot is
/// at rest: the first one wins.
pub type Pending = Arc<Mutex<Option<PyErr>>>;

/// Keeps the first error of `e` in `pending`.
pub fn keep_first(pending: &Pending, e: PyErr) {
    if let Ok(mut slot) = pending.lock()
        && slot.is_none()
    {
        *slot = Some(e);
    }
}

/// The watchdog's view of the robot: when a call last returned, whether
/// one is under way, whether it tripped.
struct WatchState {
    last_return: Mutex<(Instant, bool)>,
    tripped: AtomicBool,
    done: AtomicBool,
}

/// A Python robot and camera as a [`VelocityRobot`] and
/// [`KeypointCamera`].
pub struct PyRig {
    robot: Py<PyAny>,
    camera: Py<PyAny>,
    limits: JointLimits,
    has_advance: bool,
    n_keypoints: usize,
    image_size_px: [u32; 2],
    clock_secs: f64,
    frames: u64,
    pending: Pending,
    watch: Arc<WatchState>,
    watchdog: Option<std::thread::JoinHandle<()>>,
    watchdog_secs: Option<f64>,
}

impl PyRig {
    /// Wraps `robot` and `camera` (pictures of `image_size` pixels, width
    /// and height): reads the robot's limits and counts the camera's
    /// keypoints from one frame (which must see the arm). The watchdog
    /// stops the robot after `watchdog_secs` of wall time without a call
    /// reaching it; `None`: no watchdog.
    ///
    /// # Errors
    /// `TypeError` for an object that lacks the protocol's methods,
    /// `ValueError` for unusable limits, a camera that sees no complete
    /// arm, or a bad watchdog time.
    pub fn new(
        py: Python<'_>,
        robot: Py<PyAny>,
        camera: Py<PyAny>,
        image_size: (u32, u32),
        watchdog_secs: Option<f64>,
    ) -> PyResult<Self> {
        for method in ["limits", "send", "stop"] {
            if !robot.bind(py).hasattr(method)? {
                return Err(pyo3::exceptions::PyTypeError::new_err(format!(
                    "the robot has no method {method}(): a robot needs limits(), send(qdot) and stop() (and may have advance(dt))"
                )));
            }
        }
        if !camera.bind(py).is_callable() {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "the camera must be a callable returning an (n_keypoints, 2) array of pixels",
            ));
        }
        if let Some(s) = watchdog_secs
            && !(s.is_finite() && s > 0.0)
        {
            return Err(value_error(format!(
                "watchdog_secs must be positive, got {s}"
            )));
        }
        let limits = read_limits(robot.bind(py))?;
        let has_advance = robot.bind(py).hasattr("advance")?;
        let first = keypoints_of(&camera.bind(py).call0()?, None)?;
        let Some(first) = first else {
            return Err(value_error(
                "the camera's first frame saw nothing: it must see the arm before a run",
            ));
        };
        let watch = Arc::new(WatchState {
            last_return: Mutex::new((Instant::now(), false)),
            tripped: AtomicBool::new(false),
            done: AtomicBool::new(false),
        });
        let watchdog =
            watchdog_secs.map(|secs| spawn_watchdog(robot.clone_ref(py), Arc::clone(&watch), secs));
        Ok(Self {
            robot,
            camera,
            limits,
            has_advance,
            n_keypoints: first.len(),
            image_size_px: [image_size.0, image_size.1],
            clock_secs: 0.0,
            frames: 0,
            pending: Arc::new(Mutex::new(None)),
            watch,
            watchdog,
            watchdog_secs,
        })
    }

    /// Where callbacks put an error that should end the work.
    pub fn pending(&self) -> Pending {
        Arc::clone(&self.pending)
    }

    /// Ends the watchdog and tells the robot to stop once more; returns
    /// the first Python exception the work met, if any, to be raised.
    ///
    /// # Errors
    /// That exception.
    pub fn finish(&mut self, py: Python<'_>) -> PyResult<()> {
        self.watch.done.store(true, Ordering::SeqCst);
        if let Some(handle) = self.watchdog.take() {
            py.detach(|| {
                let _ = handle.join();
            });
        }
        if let Err(e) = self.robot.bind(py).call_method0("stop") {
            keep_first(&self.pending, e);
        }
        let pending = self.pending.lock().ok().and_then(|mut p| p.take());
        match pending {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    /// Calls the robot's `method`, watching it: a Python exception is kept
    /// to be raised later and becomes a device fault; Ctrl-C and a tripped
    /// watchdog end the work too.
    fn call_robot(
        &mut self,
        method: &str,
        args: impl for<'py> FnOnce(Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyTuple>>,
    ) -> Result<(), DeviceError> {
        if self.watch.tripped.load(Ordering::SeqCst) {
            return Err(DeviceError::Fault(format!(
                "the watchdog stopped the robot: nothing reached it for {:.2} s",
                self.watchdog_secs.unwrap_or(f64::NAN)
            )));
        }
        if self.pending.lock().is_ok_and(|p| p.is_some()) {
            return Err(DeviceError::Interrupted);
        }
        self.mark_call(true);
        let result = Python::attach(|py| -> PyResult<()> {
            py.check_signals()?;
            let args = args(py)?;
            self.robot.bind(py).call_method1(method, args)?;
            Ok(())
        });
        self.mark_call(false);
        result.map_err(|e| self.device_error(method, e))
    }

    fn mark_call(&self, under_way: bool) {
        if let Ok(mut s) = self.watch.last_return.lock() {
            *s = (Instant::now(), under_way);
        }
    }

    /// Keeps `e` and words it as a device error.
    fn device_error(&self, what: &str, e: PyErr) -> DeviceError {
        let interrupted =
            Python::attach(|py| e.is_instance_of::<pyo3::exceptions::PyKeyboardInterrupt>(py));
        let message = e.to_string();
        keep_first(&self.pending, e);
        if interrupted {
            DeviceError::Interrupted
        } else {
            DeviceError::Fault(format!("{what}: {message}"))
        }
    }
}

impl Drop for PyRig {
    fn drop(&mut self) {
        self.watch.done.store(true, Ordering::SeqCst);
    }
}

/// The robot's `limits()` as velocity limits.
fn read_limits(robot: &Bound<'_, PyAny>) -> PyResult<JointLimits> {
    let raw = robot.call_method0("limits")?;
    let v = crate::array::vector_from_py(&raw, None, "robot.limits()")?;
    if v.is_empty() {
        return Err(value_error("robot.limits() gave no actuators"));
    }
    JointLimits::velocity_only(v).map_err(|e| value_error(format!("robot.limits(): {e}")))
}

/// Keypoints from what a camera returned: `None` for `None`, else one
/// entry a row, `None` for a NaN row. With `n`, the row count must match.
fn keypoints_of(
    obj: &Bound<'_, PyAny>,
    n: Option<usize>,
) -> PyResult<Option<Vec<Option<[f64; 2]>>>> {
    if obj.is_none() {
        return Ok(None);
    }
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| value_error(format!("the camera returned something not an array ({e})")))?;
    let arr = arr.cast::<PyArray2<f64>>().map_err(|_| {
        value_error("the camera must return an (n_keypoints, 2) array of pixels (or None)")
    })?;
    let shape = arr.shape().to_vec();
    if shape[1] != 2 || n.is_some_and(|n| shape[0] != n) {
        return Err(value_error(format!(
            "the camera returned shape {shape:?}, expected ({}, 2)",
            n.map_or_else(|| "n_keypoints".to_owned(), |n| n.to_string())
        )));
    }
    let flat = arr.readonly().as_slice()?.to_vec();
    Ok(Some(
        flat.chunks_exact(2)
            .map(|p| (p[0].is_finite() && p[1].is_finite()).then_some([p[0], p[1]]))
            .collect(),
    ))
}

fn spawn_watchdog(
    robot: Py<PyAny>,
    watch: Arc<WatchState>,
    secs: f64,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let deadline = Duration::from_secs_f64(secs);
        while !watch.done.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(10));
            let stalled = watch
                .last_return
                .lock()
                .is_ok_and(|s| !s.1 && s.0.elapsed() > deadline);
            if stalled && !watch.tripped.swap(true, Ordering::SeqCst) {
                tracing::warn!("watchdog: no call reached the robot for {secs:.2} s; stopping it");
                Python::attach(|py| {
                    if let Err(e) = robot.bind(py).call_method0("stop") {
                        e.print(py);
                    }
                });
            }
        }
    })
}

impl VelocityRobot for PyRig {
    fn n_joints(&self) -> usize {
        self.limits.n_joints()
    }

    fn limits(&self) -> JointLimits {
        self.limits.clone()
    }

    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        // Nothing over the limits, non-finite or of the wrong length
        // reaches Python.
        self.limits.check_target(qdot_rad_s)?;
        let qdot = qdot_rad_s.to_vec();
        self.call_robot("send", move |py| {
            pyo3::types::PyTuple::new(py, [numpy::PyArray1::from_vec(py, qdot)])
        })
    }

    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        if !(duration_secs.is_finite() && duration_secs >= 0.0) {
            return Err(DeviceError::CommandRefused(format!(
                "a duration must be finite and non-negative, got {duration_secs}"
            )));
        }
        if self.has_advance {
            self.call_robot("advance", move |py| {
                pyo3::types::PyTuple::new(py, [duration_secs])
            })?;
        } else {
            // Hardware: its own loop runs; wait the period out, then see
            // whether the user asked to stop.
            std::thread::sleep(Duration::from_secs_f64(duration_secs));
            self.mark_call(false);
            if let Err(e) = Python::attach(|py| py.check_signals()) {
                return Err(self.device_error("Ctrl-C", e));
            }
        }
        self.clock_secs += duration_secs;
        Ok(())
    }

    fn stop(&mut self) -> Result<(), DeviceError> {
        // Stop even when an error is pending: that is when it matters.
        let result = Python::attach(|py| self.robot.bind(py).call_method0("stop").map(|_| ()));
        self.mark_call(false);
        result.map_err(|e| self.device_error("stop", e))
    }
}

impl KeypointCamera for PyRig {
    fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    fn image_size_px(&self) -> [u32; 2] {
        self.image_size_px
    }

    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let n = self.n_keypoints;
        let seen = Python::attach(|py| -> PyResult<_> {
            py.check_signals()?;
            let obj = self.camera.bind(py).call0()?;
            keypoints_of(&obj, Some(n))
        });
        let seen = seen.map_err(|e| self.device_error("camera", e))?;
        self.frames += 1;
        Ok(Observation {
            // Frames are stamped with the robot's clock, each newer than
            // the one before.
            t_secs: self.clock_secs + 1e-6 * self.frames as f64,
            keypoints_px: seen.unwrap_or_else(|| vec![None; n]),
        })
    }
}

/// Raises [`RobotError`] with `message`.
pub fn robot_error(message: impl Into<String>) -> PyErr {
    RobotError::new_err(message.into())
}
