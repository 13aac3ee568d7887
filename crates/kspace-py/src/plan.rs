//! Scenes, roadmaps (build, load, save) and planning.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use numpy::{PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;

use collision_polygon::{CheckMode, PolygonChecker, Scene as RsScene};
use kspace_study::roadmaps::{AnyMetric, BuildOptions, MetricKind, build_roadmap, load_roadmap};
use kspace_types::{ImageState, Sample};
use lazy_prm::{
    Endpoint, NoPathReason, PathFile, PathResult, PathStep, PrmError, Roadmap as RsRoadmap,
};
use metric_learned::LearnedMetric;

use crate::array::{state_from_py, state_to_py, states_to_py};
use crate::data::{Dataset, Model, to_python};
use crate::errors::{NoPathError, err, value_error};

/// Obstacles in the camera's image, grown by a safety margin.
#[pyclass(module = "kspace", frozen)]
#[derive(Clone)]
pub struct Scene {
    pub(crate) inner: RsScene,
}

#[pymethods]
impl Scene {
    /// A scene from its JSON text (`{"image_size": [640, 480],
    /// "safety_margin_px": 20, "obstacles": [{"type": "circle", "center":
    /// [430, 200], "radius": 22}]}`; `docs/formats.md`).
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        Ok(Self {
            inner: RsScene::from_json(text).map_err(err)?,
        })
    }

    /// A scene from a JSON file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        Ok(Self {
            inner: RsScene::load(&path).map_err(err)?,
        })
    }

    /// A scene without obstacles, in an image of `image_size` pixels.
    #[staticmethod]
    #[pyo3(signature = (image_size = (640, 480)))]
    fn empty(image_size: (u32, u32)) -> Self {
        Self {
            inner: RsScene::empty([image_size.0, image_size.1]),
        }
    }

    /// The scene as JSON text.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// Obstacles in the scene.
    #[getter]
    fn n_obstacles(&self) -> usize {
        self.inner.obstacles.len()
    }

    /// The margin every obstacle grows by, pixels.
    #[getter]
    fn safety_margin_px(&self) -> f64 {
        self.inner.safety_margin_px
    }

    fn __repr__(&self) -> String {
        format!(
            "Scene({} obstacles, margin {} px, image {}x{})",
            self.inner.obstacles.len(),
            self.inner.safety_margin_px,
            self.inner.image_size[0],
            self.inner.image_size[1]
        )
    }
}

/// A roadmap over image states and the metric it was built with.
#[pyclass(module = "kspace", frozen)]
pub struct Roadmap {
    inner: Mutex<(RsRoadmap<Sample>, AnyMetric)>,
    n_nodes: usize,
    n_keypoints: usize,
    metric: String,
}

impl Roadmap {
    fn of(rm: RsRoadmap<Sample>, metric: AnyMetric) -> Self {
        Self {
            n_nodes: rm.n_nodes(),
            n_keypoints: rm.n_keypoints(),
            metric: rm.metric_name().to_owned(),
            inner: Mutex::new((rm, metric)),
        }
    }

    fn lock(&self) -> PyResult<std::sync::MutexGuard<'_, (RsRoadmap<Sample>, AnyMetric)>> {
        self.inner
            .lock()
            .map_err(|_| err("the roadmap's lock is poisoned (an earlier call panicked)"))
    }
}

/// Image states from an `(n, n_keypoints, 2)` array-like.
pub(crate) fn states_of(obj: &Bound<'_, PyAny>) -> PyResult<Vec<Sample>> {
    let np = obj.py().import("numpy")?;
    let arr = np
        .call_method1("ascontiguousarray", (obj, "float64"))
        .map_err(|e| value_error(format!("states: not an array of numbers ({e})")))?;
    let arr = arr
        .cast::<PyArray3<f64>>()
        .map_err(|_| value_error("states: expected an array of shape (n, n_keypoints, 2)"))?;
    let shape = arr.shape().to_vec();
    if shape[2] != 2 || shape[1] < 2 {
        return Err(value_error(format!(
            "states: expected shape (n, n_keypoints >= 2, 2), got {shape:?}"
        )));
    }
    let flat = arr.readonly().as_slice()?.to_vec();
    flat.chunks_exact(2 * shape[1])
        .enumerate()
        .map(|(i, c)| {
            if let Some(v) = c.iter().find(|v| !v.is_finite()) {
                return Err(value_error(format!(
                    "states: state {i} has a non-finite coordinate ({v})"
                )));
            }
            ImageState::from_flat(c.to_vec())
                .map(Sample::from)
                .map_err(|e| value_error(format!("states: state {i}: {e}")))
        })
        .collect()
}

#[pymethods]
impl Roadmap {
    /// Builds a roadmap over `nodes` (a `Dataset`, whose nodes it takes,
    /// or an `(n, n_keypoints, 2)` array of image states) with `k` nearest
    /// neighbours a node under `metric`: `"image"` (pixels), `"learned"`
    /// (needs `model`) or `"joint"` (benchmarks only: needs a dataset with
    /// recorded joint angles).
    #[staticmethod]
    #[pyo3(signature = (nodes, metric = "image", *, model = None, k = 25))]
    fn build(
        py: Python<'_>,
        nodes: &Bound<'_, PyAny>,
        metric: &str,
        model: Option<&Model>,
        k: usize,
    ) -> PyResult<Self> {
        let (samples, checksum) = match nodes.cast::<Dataset>() {
            Ok(ds) => {
                let ds = &ds.get().inner;
                (ds.node_samples(), Some(ds.checksum()))
            }
            Err(_) => (states_of(nodes)?, None),
        };
        if samples.is_empty() {
            return Err(value_error("a roadmap needs at least one node"));
        }
        if k == 0 {
            return Err(value_error("k must be at least 1"));
        }
        let kind = match metric {
            "image" => MetricKind::Image,
            "learned" => MetricKind::Learned,
            "joint" => MetricKind::Joint,
            other => {
                return Err(value_error(format!(
                    "unknown metric {other:?}: one of \"image\", \"learned\", \"joint\""
                )));
            }
        };
        let n_keypoints = samples[0].image.n_keypoints();
        let learned = match (kind, model) {
            (MetricKind::Learned, Some(m)) => {
                if m.n_keypoints != n_keypoints {
                    return Err(value_error(format!(
                        "the model takes {} keypoints, the nodes have {n_keypoints}",
                        m.n_keypoints
                    )));
                }
                let path = m.path.clone();
                Some(
                    py.detach(|| LearnedMetric::load(&path, n_keypoints))
                        .map_err(err)?,
                )
            }
            (MetricKind::Learned, None) => {
                return Err(value_error("the learned metric needs model="));
            }
            (_, Some(_)) => {
                return Err(value_error(format!(
                    "model= is for the learned metric, not the {metric} one"
                )));
            }
            (_, None) => None,
        };
        let opts = BuildOptions {
            k,
            ..BuildOptions::default()
        };
        let built = py
            .detach(|| build_roadmap(samples, checksum, kind, learned.as_ref(), &opts))
            .map_err(err)?;
        let any = match learned {
            Some(m) => AnyMetric::Learned(Box::new(m)),
            None if kind == MetricKind::Joint => AnyMetric::Joint(metric_image::JointMetric),
            None => AnyMetric::Image(metric_image::ImageMetric),
        };
        let mut rm = built.roadmap;
        if kind == MetricKind::Learned {
            rm.set_insertion_candidates(Some(kspace_study::roadmaps::LEARNED_INSERTION_CANDIDATES));
        }
        rm.prepare_queries();
        Ok(Self::of(rm, any))
    }

    /// Loads a roadmap file; a learned roadmap needs its `model` (a
    /// `Model` or a path), which must be the one it was built with.
    #[staticmethod]
    #[pyo3(signature = (path, model = None))]
    fn load(py: Python<'_>, path: PathBuf, model: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let model_path: Option<PathBuf> = match model {
            None => None,
            Some(m) => match m.cast::<Model>() {
                Ok(m) => Some(m.get().path.clone()),
                Err(_) => Some(
                    m.extract::<PathBuf>()
                        .map_err(|_| value_error("model= takes a kspace.Model or a path"))?,
                ),
            },
        };
        let (rm, metric) = py
            .detach(|| -> Result<_, kspace_study::StudyError> {
                let rm = load_roadmap(&path)?;
                let metric = AnyMetric::for_roadmap(&rm, model_path.as_deref())?;
                rm.warm_up(metric.as_dyn())?;
                Ok((rm, metric))
            })
            .map_err(err)?;
        Ok(Self::of(rm, metric))
    }

    /// Saves the roadmap (checksummed; `Roadmap.load` reads it back).
    fn save(&self, py: Python<'_>, path: PathBuf) -> PyResult<()> {
        py.detach(|| self.lock().and_then(|g| g.0.save(&path).map_err(err)))
    }

    /// Nodes.
    #[getter]
    fn n_nodes(&self) -> usize {
        self.n_nodes
    }

    /// Keypoints per state.
    #[getter]
    fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// The metric's name: `"image"`, `"learned"` or `"joint"`.
    #[getter]
    fn metric(&self) -> String {
        self.metric.clone()
    }

    /// Node `idx`'s image state, `(n_keypoints, 2)` pixels.
    fn node<'py>(&self, py: Python<'py>, idx: usize) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        let g = self.lock()?;
        let Some(n) = g.0.nodes().get(idx) else {
            return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                "node {idx} does not exist (the roadmap has {} nodes)",
                self.n_nodes
            )));
        };
        Ok(state_to_py(py, &n.image))
    }

    /// Every node's image state, `(n_nodes, n_keypoints, 2)` pixels.
    fn states<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let g = self.lock()?;
        let states: Vec<_> = g.0.nodes().iter().map(|n| &n.image).collect();
        Ok(states_to_py(py, &states, self.n_keypoints))
    }

    /// Counts and weights (a dict): nodes, directed edges, components.
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let stats = self.lock()?.0.stats();
        to_python(py, &stats)
    }

    /// A lazy query: the shortest collision-free path from `start` to
    /// `goal` (each a node id or an `(n_keypoints, 2)` image state) among
    /// `scene`'s obstacles. `check` is `"swept"` (the region each body
    /// segment sweeps) or `"segments"` (the authors' cheaper test);
    /// `body_radii_px` gives the arm's half width around each segment.
    ///
    /// Raises `NoPathError` (with `reason`: `"start_in_collision"`,
    /// `"goal_in_collision"`, `"disconnected"` or `"blocked"`) when no
    /// path exists.
    #[pyo3(signature = (start, goal, scene, *, check = "swept", body_radii_px = None))]
    fn plan(
        &self,
        py: Python<'_>,
        start: &Bound<'_, PyAny>,
        goal: &Bound<'_, PyAny>,
        scene: &Scene,
        check: &str,
        body_radii_px: Option<Vec<f64>>,
    ) -> PyResult<Plan> {
        let start = self.endpoint(start, "start")?;
        let goal = self.endpoint(goal, "goal")?;
        let mode = match check {
            "swept" => CheckMode::Swept,
            "segments" => CheckMode::Segments,
            other => {
                return Err(value_error(format!(
                    "unknown check {other:?}: \"swept\" or \"segments\""
                )));
            }
        };
        let checker = PolygonChecker::new(&scene.inner, mode)
            .and_then(|c| c.with_body_radii(body_radii_px.unwrap_or_default()))
            .map_err(err)?;
        checker.check_chain(self.n_keypoints).map_err(err)?;
        let outcome = py.detach(|| -> PyResult<_> {
            let g = self.lock()?;
            let (rm, metric) = &*g;
            let t = Instant::now();
            let result = rm.query(
                &start,
                &goal,
                metric.as_dyn(),
                &checker,
                &mut rm.edge_cache(),
            );
            Ok((result, t.elapsed().as_secs_f64()))
        })?;
        match outcome {
            (Ok(path), secs) => Ok(Plan::of(&path, secs, &self.metric)),
            (
                Err(PrmError::NoPath {
                    reason,
                    edges_checked,
                    edges_invalidated,
                }),
                _,
            ) => Err(no_path(py, reason, edges_checked, edges_invalidated)),
            (Err(e), _) => Err(err(e)),
        }
    }

    fn __repr__(&self) -> String {
        format!(
            "Roadmap({} nodes, {} keypoints, metric {})",
            self.n_nodes, self.n_keypoints, self.metric
        )
    }
}

impl Roadmap {
    fn endpoint(&self, obj: &Bound<'_, PyAny>, what: &str) -> PyResult<Endpoint<Sample>> {
        if let Ok(id) = obj.extract::<i64>() {
            if id < 0 || id as usize >= self.n_nodes {
                return Err(pyo3::exceptions::PyIndexError::new_err(format!(
                    "{what}: node {id} does not exist (the roadmap has {} nodes)",
                    self.n_nodes
                )));
            }
            return Ok(Endpoint::Node(id as usize));
        }
        let state = state_from_py(obj, Some(self.n_keypoints), what)?;
        Ok(Endpoint::State(Sample::from(state)))
    }
}

/// `NoPathError` with its reason as an attribute.
fn no_path(py: Python<'_>, reason: NoPathReason, checked: usize, invalidated: usize) -> PyErr {
    let kind = match reason {
        NoPathReason::StartInCollision => "start_in_collision",
        NoPathReason::GoalInCollision => "goal_in_collision",
        NoPathReason::Disconnected => "disconnected",
        _ => "blocked",
    };
    let e = NoPathError::new_err(format!(
        "no path: {reason} ({checked} edges checked, {invalidated} invalidated)"
    ));
    let value = e.value(py);
    let _ = value.setattr("reason", kind);
    let _ = value.setattr("edges_checked", checked);
    let _ = value.setattr("edges_invalidated", invalidated);
    e
}

/// A planned path: its image states, start to goal, and what finding it
/// cost.
#[pyclass(module = "kspace", frozen)]
pub struct Plan {
    /// Roadmap node of each waypoint; `None` for a start or goal state
    /// that is not a node.
    #[pyo3(get)]
    pub nodes: Vec<Option<usize>>,
    /// Sum of the edge weights, in the metric's unit.
    #[pyo3(get)]
    pub cost: f64,
    /// Edge collision checks the query made.
    #[pyo3(get)]
    pub edges_checked: usize,
    /// Edges it found in collision.
    #[pyo3(get)]
    pub edges_invalidated: usize,
    /// Graph searches it ran.
    #[pyo3(get)]
    pub searches: usize,
    /// Wall time of the query, seconds.
    #[pyo3(get)]
    pub planning_secs: f64,
    /// The roadmap's metric.
    #[pyo3(get)]
    pub metric: String,
    states: Vec<ImageState>,
    file: PathFile,
}

impl Plan {
    fn of(path: &PathResult<Sample>, secs: f64, metric: &str) -> Self {
        Self {
            nodes: path
                .steps
                .iter()
                .map(|s| match s {
                    PathStep::Node(i) => Some(*i),
                    PathStep::Start | PathStep::Goal => None,
                })
                .collect(),
            cost: path.cost,
            edges_checked: path.edges_checked,
            edges_invalidated: path.edges_invalidated,
            searches: path.searches,
            planning_secs: secs,
            metric: metric.to_owned(),
            states: path.states.iter().map(|s| s.image.clone()).collect(),
            file: PathFile::new(metric, path, secs),
        }
    }

    /// The waypoints' image states.
    pub(crate) fn image_states(&self) -> &[ImageState] {
        &self.states
    }
}

#[pymethods]
impl Plan {
    /// The waypoints' image states, `(n_waypoints, n_keypoints, 2)`
    /// pixels.
    #[getter]
    fn states<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let n = self.states.first().map_or(0, ImageState::n_keypoints);
        let refs: Vec<_> = self.states.iter().collect();
        states_to_py(py, &refs, n)
    }

    /// Writes the path file `plan` writes (`run --path` reads it).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.file.write(&path).map_err(err)
    }

    fn __len__(&self) -> usize {
        self.states.len()
    }

    fn __repr__(&self) -> String {
        format!(
            "Plan({} waypoints, cost {:.4} ({}), {} edges checked, {:.2} ms)",
            self.states.len(),
            self.cost,
            self.metric,
            self.edges_checked,
            self.planning_secs * 1e3
        )
    }
}
