//! Datasets (load, info, export, collect) and the learned distance (train,
//! load).

use std::path::PathBuf;

use numpy::PyArray2;
use pyo3::prelude::*;

use metric_learned::{LearnedMetric, ModelCard, TrainConfig, TrainingSet};
use sampler_dataset::{CollectConfig, Dataset as RsDataset, DatasetSummary, PairConfig, RigRecord};

use crate::array::{rows_to_py, state_from_py, states_to_py, vector_from_py};
use crate::errors::{err, value_error};
use crate::rig::{PyRig, keep_first};

/// `value` (anything serde writes) as the Python object `json.loads`
/// makes of it.
pub fn to_python<'py>(
    py: Python<'py>,
    value: &impl serde::Serialize,
) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(err)?;
    py.import("json")?.call_method1("loads", (text,))
}

/// A recorded dataset: image states (keypoints in pixels), the commanded
/// velocities, and which frames are roadmap nodes.
#[pyclass(module = "kspace", frozen)]
pub struct Dataset {
    pub(crate) inner: RsDataset,
}

#[pymethods]
impl Dataset {
    /// Loads a dataset file (`dataset.bin`, or a folder holding one).
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py.detach(|| RsDataset::load(&path)).map_err(err)?;
        Ok(Self { inner })
    }

    /// Imports a dataset from the JSON export (`dataset export`).
    #[staticmethod]
    fn import_json(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let inner = py
            .detach(|| sampler_dataset::json::import(&path))
            .map_err(err)?;
        Ok(Self { inner })
    }

    /// Saves the dataset (`.bin`); returns the path written.
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<PathBuf> {
        py.detach(|| self.inner.save(&path)).map_err(err)
    }

    /// Writes the dataset as JSON (the documented, schema-checked format).
    fn export_json(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| sampler_dataset::json::export(&self.inner, &path))
            .map_err(err)
    }

    /// Frames recorded.
    #[getter]
    fn n_frames(&self) -> usize {
        self.inner.frames().len()
    }

    /// Frames that are roadmap nodes.
    #[getter]
    fn n_nodes(&self) -> usize {
        self.inner.node_frames().len()
    }

    /// Keypoints per image state.
    #[getter]
    fn n_keypoints(&self) -> usize {
        self.inner.meta().n_keypoints
    }

    /// The joints (0-based) that moved, in velocity order.
    #[getter]
    fn moving_joints(&self) -> Vec<usize> {
        self.inner.meta().moving_joints.clone()
    }

    /// The content checksum, as the model card and roadmaps record it
    /// (16 hex digits).
    #[getter]
    fn checksum(&self) -> String {
        format!("{:016x}", self.inner.checksum())
    }

    /// Counts, coverage and label noise, as `dataset info --json` gives
    /// them (a dict).
    fn info<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &DatasetSummary::of(&self.inner))
    }

    /// Image states, `(n, n_keypoints, 2)` pixels: the roadmap nodes, or
    /// with `nodes_only=False` every frame.
    #[pyo3(signature = (nodes_only = true))]
    fn states<'py>(&self, py: Python<'py>, nodes_only: bool) -> Bound<'py, numpy::PyArray3<f64>> {
        let frames = self.inner.frames();
        let states: Vec<_> = if nodes_only {
            self.inner
                .node_frames()
                .iter()
                .map(|&i| &frames[i].keypoints)
                .collect()
        } else {
            frames.iter().map(|f| &f.keypoints).collect()
        };
        states_to_py(py, &states, self.inner.meta().n_keypoints)
    }

    /// The commanded joint velocities of every frame, `(n_frames,
    /// n_joints)` rad/s, or `None` when the dataset has none.
    fn velocities<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.per_frame(py, |f| f.velocities_rad_s.as_ref())
    }

    /// Ground-truth joint angles of every frame (benchmarks only), or
    /// `None` when they were not recorded.
    fn joints<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f64>>> {
        self.per_frame(py, |f| f.joints_rad.as_ref())
    }

    fn __len__(&self) -> usize {
        self.inner.frames().len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Dataset({} frames, {} nodes, {} keypoints, {} joints, checksum {:016x})",
            self.inner.frames().len(),
            self.inner.node_frames().len(),
            self.inner.meta().n_keypoints,
            self.inner.meta().moving_joints.len(),
            self.inner.checksum()
        )
    }
}

impl Dataset {
    /// One joint vector a frame as an `(n_frames, n_joints)` array, or
    /// `None` when a frame lacks it.
    fn per_frame<'py>(
        &self,
        py: Python<'py>,
        of: impl Fn(&sampler_dataset::Frame) -> Option<&kspace_types::JointVector>,
    ) -> Option<Bound<'py, PyArray2<f64>>> {
        let rows: Option<Vec<Vec<f64>>> = self
            .inner
            .frames()
            .iter()
            .map(|f| of(f).map(|v| v.as_slice().to_vec()))
            .collect();
        rows.map(|r| rows_to_py(py, &r, self.inner.meta().moving_joints.len()))
    }
}

/// A trained learned distance (TorchScript), with its model card.
#[pyclass(module = "kspace", frozen)]
pub struct Model {
    pub(crate) path: PathBuf,
    pub(crate) metric: std::sync::Mutex<LearnedMetric>,
    pub(crate) n_keypoints: usize,
    n_joints: usize,
    checksum: u64,
}

impl Model {
    fn of(path: PathBuf, metric: LearnedMetric) -> Self {
        Self {
            path,
            n_keypoints: metric.n_keypoints(),
            n_joints: metric.n_joints(),
            checksum: metric.checksum(),
            metric: std::sync::Mutex::new(metric),
        }
    }
}

#[pymethods]
impl Model {
    /// Loads a model file for states of `n_keypoints` (default: the count
    /// its model card records).
    #[staticmethod]
    #[pyo3(signature = (path, n_keypoints = None))]
    fn load(py: Python<'_>, path: PathBuf, n_keypoints: Option<usize>) -> PyResult<Self> {
        let n = match n_keypoints {
            Some(n) => n,
            None => {
                ModelCard::read(&ModelCard::path_for(&path))
                    .map_err(|e| {
                        err(format!(
                            "{e}; pass n_keypoints= for a model without its card"
                        ))
                    })?
                    .n_keypoints
            }
        };
        let metric = py.detach(|| LearnedMetric::load(&path, n)).map_err(err)?;
        Ok(Self::of(path, metric))
    }

    /// The file it was loaded from.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// Keypoints per state it takes.
    #[getter]
    fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// Joints per displacement it predicts.
    #[getter]
    fn n_joints(&self) -> usize {
        self.n_joints
    }

    /// Its checksum (16 hex digits), as roadmaps built with it record it.
    #[getter]
    fn checksum(&self) -> String {
        format!("{:016x}", self.checksum)
    }

    /// The learned distance from state `a` to state `b` (each
    /// `(n_keypoints, 2)` pixels): the predicted joint displacement's norm.
    fn distance(&self, a: &Bound<'_, PyAny>, b: &Bound<'_, PyAny>) -> PyResult<f64> {
        use kspace_types::Metric;
        let a = kspace_types::Sample::from(state_from_py(a, Some(self.n_keypoints), "a")?);
        let b = kspace_types::Sample::from(state_from_py(b, Some(self.n_keypoints), "b")?);
        let metric = self
            .metric
            .lock()
            .map_err(|_| err("the model's lock is poisoned"))?;
        metric.distance(&a, &b).map_err(err)
    }

    /// The model card (a dict): data, configuration, held-out scores.
    fn card<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let card = ModelCard::read(&ModelCard::path_for(&self.path)).map_err(err)?;
        to_python(py, &card)
    }

    fn __repr__(&self) -> String {
        format!(
            "Model({}, {} keypoints, {} joints, checksum {:016x})",
            self.path.display(),
            self.n_keypoints,
            self.n_joints,
            self.checksum
        )
    }
}

/// Trains the learned distance on `dataset`'s consecutive and chained
/// pairs, writes the TorchScript model to `out` with its card beside it,
/// and returns it loaded. `progress(epoch, epochs, val_loss)` is called
/// after every epoch; Ctrl-C (or an exception from `progress`) stops
/// training after the epoch under way, and nothing is written.
#[pyfunction]
#[pyo3(signature = (dataset, out, *, epochs = 60, batch_size = 256, learning_rate = 1e-3, patience = 15, seed = 0, max_pairs = 0, chains_per_frame = 3, progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn train(
    py: Python<'_>,
    dataset: &Dataset,
    out: PathBuf,
    epochs: usize,
    batch_size: usize,
    learning_rate: f64,
    patience: usize,
    seed: u64,
    max_pairs: usize,
    chains_per_frame: usize,
    progress: Option<Py<PyAny>>,
) -> PyResult<Model> {
    let ds = &dataset.inner;
    let pairs = PairConfig {
        chains_per_frame,
        seed,
        ..PairConfig::default()
    };
    let cfg = TrainConfig {
        epochs,
        batch_size,
        learning_rate,
        patience,
        seed,
        ..TrainConfig::default()
    };
    let mut interrupted: Option<PyErr> = None;
    let result = py.detach(|| {
        let set = TrainingSet::from_dataset(ds, &pairs, max_pairs)?;
        metric_learned::train_until(&set, &cfg, &out, |e| {
            Python::attach(|py| {
                let outcome = py.check_signals().and_then(|()| match &progress {
                    Some(cb) => cb.call1(py, (e.epoch, epochs, e.loss.val)).map(|_| ()),
                    None => Ok(()),
                });
                match outcome {
                    Ok(()) => std::ops::ControlFlow::Continue(()),
                    Err(e) => {
                        interrupted = Some(e);
                        std::ops::ControlFlow::Break(())
                    }
                }
            })
        })
    });
    if let Some(e) = interrupted {
        // Ctrl-C or the progress callback's exception, after an epoch:
        // nothing was written.
        return Err(e);
    }
    let report = result.map_err(err)?;
    let metric = py
        .detach(|| LearnedMetric::load_without_card(&out, ds.meta().n_keypoints))
        .map_err(err)?;
    let card = ModelCard::describe(&out, &metric, ds.checksum(), cfg, report);
    card.write(&ModelCard::path_for(&out)).map_err(err)?;
    Ok(Model::of(out, metric))
}

/// Collects a dataset by the paper's eq. 1 sweep: every actuator swept
/// over its range with `res` steps a crossing, turned around by dead
/// reckoning from `start` (no joint read-out needed). `robot` and `camera`
/// follow the protocol of `kspace.run`. The robot is stopped on every
/// exit path. `progress(done, total)` is called now and then.
#[pyfunction]
#[pyo3(signature = (robot, camera, *, start, ranges, res, n_frames, frame_hz = 15.0, v_max = 1.0, subsample = 5, border_px = 10.0, image_size = (640, 480), description = String::from("a robot written in Python"), watchdog_secs = 1.0, progress = None))]
#[allow(clippy::too_many_arguments)]
pub fn collect(
    py: Python<'_>,
    robot: Py<PyAny>,
    camera: Py<PyAny>,
    start: &Bound<'_, PyAny>,
    ranges: Vec<(f64, f64)>,
    res: Vec<u32>,
    n_frames: usize,
    frame_hz: f64,
    v_max: f64,
    subsample: usize,
    border_px: f64,
    image_size: (u32, u32),
    description: String,
    watchdog_secs: Option<f64>,
    progress: Option<Py<PyAny>>,
) -> PyResult<Dataset> {
    let start = vector_from_py(start, Some(ranges.len()), "start")?;
    if !(frame_hz.is_finite() && frame_hz > 0.0) {
        return Err(value_error(format!(
            "frame_hz must be positive, got {frame_hz}"
        )));
    }
    let config = CollectConfig {
        sweep_ranges_rad: ranges.iter().map(|&(lo, hi)| [lo, hi]).collect(),
        res,
        step_secs: 1.0 / frame_hz,
        v_max_rad_s: v_max,
        frame_hz,
        n_frames,
        border_px,
        // No table line: a user's arm has its own workspace.
        table_row_px: f64::INFINITY,
        table_from_keypoint: 0,
        subsample,
    };
    let mut rig = PyRig::new(py, robot, camera, image_size, watchdog_secs)?;
    let record = RigRecord {
        description,
        camera: None,
        keypoints: Vec::new(),
    };
    let pending = rig.pending();
    let result = py.detach(|| {
        let mut last_report = std::time::Instant::now();
        sampler_dataset::collect(&mut rig, &start, &config, &record, |done, total| {
            if last_report.elapsed().as_secs_f64() < 0.5 && done < total {
                return;
            }
            last_report = std::time::Instant::now();
            if let Some(cb) = &progress
                && let Err(e) = Python::attach(|py| cb.call1(py, (done, total)))
            {
                // The robot's next call sees it and the sweep ends.
                keep_first(&pending, e);
            }
        })
    });
    rig.finish(py)?;
    let (inner, _) = result.map_err(err)?;
    Ok(Dataset { inner })
}
