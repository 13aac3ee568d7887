//! Roadmaps: which distance weighs them ([`MetricKind`]) and which search
//! joins their nodes ([`KnnKind`]), building one ([`build_roadmap`], the
//! table of the two that `roadmap build` and the study share), the metric
//! a roadmap was built with ([`AnyMetric`], loading and checking the
//! learned model) and [`load_roadmap`], which sets one up for queries.

use std::path::Path;
use std::time::Instant;

use crate::error::{Result, StudyError};
use serde::Serialize;

use kspace_types::{KNearest, Metric, Sample};
use lazy_prm::{BuildConfig, Roadmap, RoadmapInfo};
use metric_image::{HnswKnn, ImageExactKnn, ImageMetric, JointExactKnn, JointMetric};
use metric_learned::{
    Inference, LearnedExactKnn, LearnedFastKnn, LearnedMetric, LearnedScreenedKnn,
};

/// Which distance weighs a roadmap's edges. A roadmap file keeps its
/// name (`image`, `joint`, `learned`); [`MetricKind::of`] reads it back.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum MetricKind {
    /// Joint space (benchmark only: needs the recorded joint angles).
    Joint,
    /// The learned distance.
    Learned,
    /// Image-space Euclidean distance (eq. 5).
    Image,
}

impl MetricKind {
    /// The three, in the paper's order.
    pub const ALL: [Self; 3] = [Self::Joint, Self::Learned, Self::Image];

    /// "joint", "learned", "image": the name a roadmap file keeps.
    pub fn name(self) -> &'static str {
        match self {
            Self::Joint => "joint",
            Self::Learned => "learned",
            Self::Image => "image",
        }
    }

    /// The kind of a roadmap, from the metric name it keeps.
    ///
    /// # Errors
    /// A metric this build does not know.
    pub fn of(rm: &Roadmap<Sample>) -> Result<Self> {
        rm.metric_name().parse().map_err(StudyError::Input)
    }
}

impl std::fmt::Display for MetricKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for MetricKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown metric {s:?} (image, joint or learned)"))
    }
}

/// Which k-nearest search joins a roadmap's nodes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum KnnKind {
    /// The metric's own: exact for image and joint, fast for learned.
    #[default]
    Auto,
    /// Exact (for learned: every pair through the network).
    Exact,
    /// HNSW (image metric only).
    Hnsw,
    /// Candidates re-ranked by the network (learned metric only).
    Fast,
    /// Every pair screened in bfloat16 through the folded weights, the
    /// best k + 25 scored again in float32 (learned metric only).
    Screened,
}

/// How a roadmap is built.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildOptions {
    /// The neighbour search.
    pub knn: KnnKind,
    /// Neighbours per node.
    pub k: usize,
    /// Landmarks for the queries' A* lower bounds.
    pub landmarks: usize,
    /// The fast learned search's candidates from the learned embedding.
    pub embedding_candidates: usize,
    /// The fast learned search's candidates from image space.
    pub image_candidates: usize,
    /// Keep a node only when no node kept before it lies closer than this,
    /// pixels (image space), first.
    pub thin_px: Option<f64>,
    /// Each node's nearest in image space also joined to it, weighted by
    /// the roadmap's metric ([`BuildConfig::image_neighbours`]); `None`:
    /// [`BuildOptions::image_neighbours_for`]'s default.
    pub image_neighbours: Option<usize>,
}

impl BuildOptions {
    /// The image-space neighbours a `kind` roadmap gets: those asked for,
    /// else `k` for the learned roadmap (it then keeps the image roadmap's
    /// edges as candidates, and connects in clutter wherever the image
    /// roadmap does: `docs/experiments.md`) and none for the others.
    pub fn image_neighbours_for(&self, kind: MetricKind) -> usize {
        self.image_neighbours.unwrap_or(match kind {
            MetricKind::Learned => self.k,
            MetricKind::Joint | MetricKind::Image => 0,
        })
    }
}

impl Default for BuildOptions {
    fn default() -> Self {
        let fast = LearnedFastKnn::defaults();
        Self {
            knn: KnnKind::Auto,
            k: 25,
            landmarks: lazy_prm::DEFAULT_LANDMARKS,
            embedding_candidates: fast.0,
            image_candidates: fast.1,
            thin_px: None,
            image_neighbours: None,
        }
    }
}

/// A built roadmap and how it went.
#[derive(Debug)]
pub struct Built {
    /// The roadmap, its dataset's (and model's) checksum recorded.
    pub roadmap: Roadmap<Sample>,
    /// The build's time (neighbours, edges, landmarks), seconds.
    pub build_secs: f64,
    /// The nodes before thinning, when they were thinned.
    pub thinned_from: Option<usize>,
}

/// Builds the `kind` roadmap of `nodes` (`learned`: the model, for the
/// learned metric), recording `dataset_checksum` and the model's.
///
/// # Errors
/// A search that does not fit the metric (HNSW beyond image space, a
/// learned search for another metric, the screened search without the
/// model's folded weights), the joint metric on nodes without joint
/// angles, the learned metric without a model, and the build's own
/// errors.
pub fn build_roadmap(
    mut nodes: Vec<Sample>,
    dataset_checksum: Option<u64>,
    kind: MetricKind,
    learned: Option<&LearnedMetric>,
    opts: &BuildOptions,
) -> Result<Built> {
    let mut thinned_from = None;
    if let Some(min_px) = opts.thin_px {
        let kept = metric_image::thin(&nodes, min_px)?;
        thinned_from = Some(nodes.len());
        nodes = kept.into_iter().map(|i| nodes[i].clone()).collect();
    }
    if kind == MetricKind::Joint && nodes.iter().any(|n| n.joints_rad.is_none()) {
        return Err(StudyError::Input(
            "the joint metric needs recorded joint angles, and these nodes have none".into(),
        ));
    }
    let cfg = BuildConfig {
        k: opts.k,
        bidirectional: true,
        landmarks: opts.landmarks,
        image_neighbours: opts.image_neighbours_for(kind),
    };
    let mut info = RoadmapInfo {
        dataset_checksum,
        model_checksum: None,
    };
    let (metric, search): (&dyn Metric<Sample>, Box<dyn KNearest<Sample> + '_>) =
        match (kind, opts.knn) {
            (MetricKind::Image, KnnKind::Auto | KnnKind::Exact) => {
                (&ImageMetric, Box::new(ImageExactKnn))
            }
            (MetricKind::Image, KnnKind::Hnsw) => (&ImageMetric, Box::new(HnswKnn::default())),
            (MetricKind::Joint, KnnKind::Auto | KnnKind::Exact) => {
                (&JointMetric, Box::new(JointExactKnn))
            }
            (
                MetricKind::Learned,
                knn @ (KnnKind::Auto | KnnKind::Exact | KnnKind::Fast | KnnKind::Screened),
            ) => {
                let Some(learned) = learned else {
                    return Err(StudyError::Input(
                        "the learned metric needs its model".into(),
                    ));
                };
                info.model_checksum = Some(learned.checksum());
                (learned, learned_search(learned, knn, opts)?)
            }
            (m, k) => {
                return Err(StudyError::Config(format!(
                    "the {k:?} search does not apply to the {m} metric"
                )));
            }
        };
    let t = Instant::now();
    let mut roadmap = Roadmap::build(nodes, metric, search.as_ref(), cfg)?;
    let build_secs = t.elapsed().as_secs_f64();
    roadmap.set_info(info);
    Ok(Built {
        roadmap,
        build_secs,
        thinned_from,
    })
}

/// The learned metric's search `knn`.
fn learned_search<'a>(
    learned: &'a LearnedMetric,
    knn: KnnKind,
    opts: &BuildOptions,
) -> Result<Box<dyn KNearest<Sample> + 'a>> {
    Ok(match knn {
        KnnKind::Exact => Box::new(LearnedExactKnn(learned)),
        KnnKind::Screened => {
            if learned.inference() != Inference::Folded {
                return Err(StudyError::Input(format!(
                    "the screened search needs the model's folded weights ({}, written by model train); the exact search runs without them",
                    LearnedMetric::folded_path(learned.path()).display()
                )));
            }
            Box::new(LearnedScreenedKnn::new(learned))
        }
        // The image-space neighbours the roadmap joins are candidates too:
        // scored in the search's one batch, and ranked with the rest.
        _ => Box::new(LearnedFastKnn {
            embedding_candidates: opts.embedding_candidates,
            image_candidates: opts
                .image_candidates
                .max(opts.image_neighbours_for(MetricKind::Learned)),
            ..LearnedFastKnn::new(learned)
        }),
    })
}

/// The metric a roadmap was built with, ready for queries.
pub enum AnyMetric {
    /// Eq. 5.
    Image(ImageMetric),
    /// Encoders (benchmark only).
    Joint(JointMetric),
    /// The network.
    Learned(Box<LearnedMetric>),
}

impl AnyMetric {
    /// As a trait object.
    pub fn as_dyn(&self) -> &dyn Metric<Sample> {
        match self {
            Self::Image(m) => m,
            Self::Joint(m) => m,
            Self::Learned(m) => m.as_ref(),
        }
    }

    /// The metric of `rm`, loading `model` for a learned roadmap and
    /// checking that it is the model the roadmap was built with.
    pub fn for_roadmap(rm: &Roadmap<Sample>, model: Option<&Path>) -> Result<Self> {
        match MetricKind::of(rm)? {
            MetricKind::Image => Ok(Self::Image(ImageMetric)),
            MetricKind::Joint => Ok(Self::Joint(JointMetric)),
            MetricKind::Learned => {
                let Some(model) = model else {
                    return Err(StudyError::Input(
                        "this roadmap was built with the learned metric: pass its model with --model MODEL.pt".into(),
                    ));
                };
                let m = LearnedMetric::load(model, rm.n_keypoints())?;
                if let Some(expected) = rm.info().model_checksum
                    && expected != m.checksum()
                {
                    return Err(StudyError::Input(format!(
                        "{} is not the model this roadmap was built with (checksum {:016x}, roadmap expects {expected:016x})",
                        model.display(),
                        m.checksum()
                    )));
                }
                Ok(Self::Learned(Box::new(m)))
            }
        }
    }
}

/// Image-space candidates for joining an arbitrary start or goal to a
/// learned roadmap (its neighbours under the learned distance lie among
/// them; measured in `docs/benchmarks.md`).
pub const LEARNED_INSERTION_CANDIDATES: usize = 512;

/// Loads a roadmap, set up for queries: a learned roadmap's insertion
/// candidates, and everything the first query would otherwise build
/// ([`Roadmap::prepare_queries`]), so that it is as fast as the rest.
pub fn load_roadmap(path: &Path) -> Result<Roadmap<Sample>> {
    let mut rm = Roadmap::<Sample>::load(path)?;
    MetricKind::of(&rm).map_err(|e| StudyError::Input(format!("{}: {e}", path.display())))?;
    if rm.metric_name() == MetricKind::Learned.name() {
        rm.set_insertion_candidates(Some(LEARNED_INSERTION_CANDIDATES));
    }
    rm.prepare_queries();
    Ok(rm)
}
