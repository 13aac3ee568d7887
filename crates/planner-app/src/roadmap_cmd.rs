//! `planner-app roadmap ...`: build, info, export.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Result, bail};
use clap::{Args, Subcommand, ValueEnum};

use kspace_types::{KNearest, Metric, Sample};
use lazy_prm::{BuildConfig, Roadmap, RoadmapInfo};
use metric_image::{HnswKnn, ImageExactKnn, ImageMetric, JointExactKnn, JointMetric};
use metric_learned::{
    Inference, LearnedExactKnn, LearnedFastKnn, LearnedMetric, LearnedScreenedKnn,
};
use sampler_dataset::Dataset;

#[derive(Debug, Subcommand)]
pub enum RoadmapCommand {
    /// Build a roadmap over a dataset's nodes.
    Build(BuildArgs),
    /// Print a roadmap's counts.
    Info {
        /// The roadmap file.
        roadmap: PathBuf,
    },
    /// Export nodes and weighted edges as JSON.
    Export {
        /// The roadmap file.
        roadmap: PathBuf,
        /// The JSON file to write.
        #[arg(long)]
        json: PathBuf,
    },
}

/// Which distance weighs the edges.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum MetricKind {
    /// Euclidean distance of the keypoints (eq. 5).
    Image,
    /// Euclidean distance of the recorded joint angles (benchmark only).
    Joint,
    /// The learned distance (needs --model).
    Learned,
}

/// Which neighbour search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KnnKind {
    /// The metric's default: exact for image and joint, fast for learned.
    Auto,
    /// Exact (for learned: every pair through the network).
    Exact,
    /// HNSW (image metric only).
    Hnsw,
    /// Candidates re-ranked by the network (learned metric only).
    Fast,
    /// Every pair screened in bfloat16, the best k + 25 scored again in
    /// float32 (learned metric with its folded weights; the exact search's
    /// neighbours on the demo's model, in 15-16 s against its 18-22 s).
    Screened,
}

#[derive(Debug, Args)]
pub struct BuildArgs {
    /// Dataset folder (or file).
    #[arg(long)]
    pub dataset: PathBuf,
    /// The metric.
    #[arg(long, value_enum)]
    pub metric: MetricKind,
    /// The learned model (TorchScript), for --metric learned.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Neighbours per node (below the node count).
    #[arg(long, default_value_t = 25, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    pub k: usize,
    /// Neighbour search.
    #[arg(long, value_enum, default_value_t = KnnKind::Auto)]
    pub knn: KnnKind,
    /// Landmarks for the queries' A* lower bounds (0: none; more bound
    /// tighter and cost two numbers a node each).
    #[arg(long, default_value_t = lazy_prm::DEFAULT_LANDMARKS,
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=lazy_prm::MAX_LANDMARKS as u64))]
    pub landmarks: usize,
    /// Fast learned k-nearest: candidates per node from the learned
    /// embedding (more: higher recall, slower).
    #[arg(long, default_value_t = 56, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    pub embedding_candidates: usize,
    /// Fast learned k-nearest: candidates per node from image space.
    #[arg(long, default_value_t = 8, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=1000))]
    pub image_candidates: usize,
    /// Thin the dataset's nodes first: keep a node only when no node kept
    /// before it lies closer than this many pixels (image space). For
    /// large collections, whose queries slow down with their density.
    #[arg(long)]
    pub thin_px: Option<f64>,
    /// The roadmap file to write.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(cmd: RoadmapCommand) -> Result<()> {
    match cmd {
        RoadmapCommand::Build(a) => {
            crate::common::refuse_overwriting_inputs(
                &[Some(&a.dataset), a.model.as_deref()],
                &[Some(&a.out)],
            )?;
            let (rm, secs) = build(&a)?;
            rm.save(&a.out)?;
            print_info(&rm);
            outln!("built in {secs:.3} s; wrote {}", a.out.display());
            if a.thin_px.is_none() {
                dense_hint(&rm);
            }
            Ok(())
        }
        RoadmapCommand::Info { roadmap } => {
            print_info(&Roadmap::<Sample>::load(&roadmap)?);
            Ok(())
        }
        RoadmapCommand::Export { roadmap, json } => {
            crate::common::refuse_overwriting_inputs(&[Some(&roadmap)], &[Some(&json)])?;
            let rm = Roadmap::<Sample>::load(&roadmap)?;
            rm.export_json(&json)?;
            outln!(
                "wrote {} ({} nodes, {} directed edges)",
                json.display(),
                rm.n_nodes(),
                rm.n_directed_edges()
            );
            Ok(())
        }
    }
}

/// Builds the roadmap; returns it with the build time in seconds.
pub fn build(a: &BuildArgs) -> Result<(Roadmap<Sample>, f64)> {
    let ds = Dataset::load(&a.dataset)?;
    build_from(&ds, a)
}

/// Builds a roadmap over `ds`'s nodes as `a` says (its dataset path
/// unused); the time excludes loading.
pub fn build_from(ds: &Dataset, a: &BuildArgs) -> Result<(Roadmap<Sample>, f64)> {
    let (metric, model, k, knn) = (a.metric, a.model.as_deref(), a.k, a.knn);
    let mut nodes = ds.node_samples();
    if let Some(min_px) = a.thin_px {
        let kept = metric_image::thin(&nodes, min_px)?;
        eprintln!(
            "thinned {} nodes to {} (none closer than {min_px} px)",
            nodes.len(),
            kept.len()
        );
        nodes = kept.into_iter().map(|i| nodes[i].clone()).collect();
    }
    if metric == MetricKind::Joint && nodes.iter().any(|n| n.joints_rad.is_none()) {
        bail!("the joint metric needs recorded joint angles, and this dataset has none");
    }
    let cfg = BuildConfig {
        k,
        bidirectional: true,
        landmarks: a.landmarks,
    };
    let mut info = RoadmapInfo {
        dataset_checksum: Some(ds.checksum()),
        model_checksum: None,
    };
    let learned;
    let (m, search): (&dyn Metric<Sample>, Box<dyn KNearest<Sample> + '_>) = match (metric, knn) {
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
            let Some(model) = model else {
                bail!("--metric learned needs --model MODEL.pt");
            };
            learned = LearnedMetric::load(model, ds.meta().n_keypoints)?;
            info.model_checksum = Some(learned.checksum());
            if knn == KnnKind::Exact {
                let n = nodes.len();
                eprintln!(
                    "exact learned k-nearest: {} ordered pairs through the network (18-22 s at 2,950 nodes on 2 cores; --knn screened gave the same neighbours on the demo's model in 15-19 s)",
                    n * n
                );
                (&learned, Box::new(LearnedExactKnn(&learned)))
            } else if knn == KnnKind::Screened {
                if learned.inference() != Inference::Folded {
                    bail!(
                        "--knn screened needs the model's folded weights ({}, written by model train); --knn exact runs without them",
                        LearnedMetric::folded_path(model).display()
                    );
                }
                (&learned, Box::new(LearnedScreenedKnn::new(&learned)))
            } else {
                (
                    &learned,
                    Box::new(LearnedFastKnn {
                        embedding_candidates: a.embedding_candidates,
                        image_candidates: a.image_candidates,
                        ..LearnedFastKnn::new(&learned)
                    }),
                )
            }
        }
        (m, k) => bail!("--knn {k:?} does not apply to the {m:?} metric"),
    };
    let t = Instant::now();
    let mut rm = Roadmap::build(nodes, m, search.as_ref(), cfg)?;
    let secs = t.elapsed().as_secs_f64();
    rm.set_info(info);
    Ok((rm, secs))
}

/// The thinning distance of the dense-roadmap hint, pixels: the 295,000-
/// node collection thinned to 15 px planned 25x faster and found more and
/// shorter paths (`docs/benchmarks.md`, scale).
const HINT_THIN_PX: f64 = 15.0;

/// Says so when most nodes lie within a few pixels of others: the k
/// nearest of such a roadmap are all close by, so its paths wind, its free
/// space falls into islands and its queries are slow.
fn dense_hint(rm: &Roadmap<Sample>) {
    let Ok(kept) = metric_image::thin(rm.nodes(), HINT_THIN_PX) else {
        return;
    };
    if kept.len() * 2 < rm.n_nodes() {
        eprintln!(
            "note: these nodes lie densely (thinned to {HINT_THIN_PX} px they would be {} of {}); a dense roadmap's paths wind and its queries are slower (docs/benchmarks.md, scale): --thin-px {HINT_THIN_PX} builds a thinned one",
            kept.len(),
            rm.n_nodes()
        );
    }
}

fn print_info(rm: &Roadmap<Sample>) {
    let s = rm.stats();
    outln!(
        "{} roadmap, {}: {} nodes, {} directed edges (k = {}), mean out-degree {:.1}, {} connected component(s), {} landmarks",
        rm.metric_name(),
        if rm.is_directed() {
            "directed"
        } else {
            "undirected"
        },
        s.n_nodes,
        s.n_directed_edges,
        rm.k(),
        s.mean_out_degree,
        s.n_components,
        s.n_landmarks
    );
    outln!(
        "edge weights: min {:.4}  mean {:.4}  max {:.4}",
        s.weight_min_mean_max[0],
        s.weight_min_mean_max[1],
        s.weight_min_mean_max[2]
    );
    if let Some(c) = rm.info().dataset_checksum {
        outln!("dataset checksum {c:016x}");
    }
    if let Some(c) = rm.info().model_checksum {
        outln!("model checksum {c:016x}");
    }
}
