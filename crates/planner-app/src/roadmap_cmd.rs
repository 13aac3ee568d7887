//! `planner-app roadmap ...`: build, info, export.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, Subcommand, ValueEnum};

use kspace_study::roadmaps::{BuildOptions, KnnKind, MetricKind, build_roadmap};
use kspace_types::Sample;
use lazy_prm::Roadmap;
use metric_learned::LearnedMetric;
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
pub enum MetricArg {
    /// Euclidean distance of the keypoints (eq. 5).
    Image,
    /// Euclidean distance of the recorded joint angles (benchmark only).
    Joint,
    /// The learned distance (needs --model).
    Learned,
}

/// Which neighbour search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum KnnArg {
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
    pub metric: MetricArg,
    /// The learned model (TorchScript), for --metric learned.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Neighbours per node (below the node count).
    #[arg(long, default_value_t = 25, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=1000))]
    pub k: usize,
    /// Neighbour search.
    #[arg(long, value_enum, default_value_t = KnnArg::Auto)]
    pub knn: KnnArg,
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
    /// Also join each node to this many of its nearest in image space,
    /// weighted by the roadmap's metric (default: k for the learned
    /// metric, so that its roadmap connects wherever the image roadmap
    /// does; 0 for the others; 0 for the paper's learned roadmap).
    #[arg(long, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(0..=1000))]
    pub image_neighbours: Option<usize>,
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

impl From<MetricArg> for MetricKind {
    fn from(m: MetricArg) -> Self {
        match m {
            MetricArg::Image => Self::Image,
            MetricArg::Joint => Self::Joint,
            MetricArg::Learned => Self::Learned,
        }
    }
}

impl From<KnnArg> for KnnKind {
    fn from(k: KnnArg) -> Self {
        match k {
            KnnArg::Auto => Self::Auto,
            KnnArg::Exact => Self::Exact,
            KnnArg::Hnsw => Self::Hnsw,
            KnnArg::Fast => Self::Fast,
            KnnArg::Screened => Self::Screened,
        }
    }
}

/// Builds the roadmap ([`build_roadmap`]); returns it with the build time
/// in seconds.
pub fn build(a: &BuildArgs) -> Result<(Roadmap<Sample>, f64)> {
    let ds = Dataset::load(&a.dataset)?;
    let kind = MetricKind::from(a.metric);
    let learned = match (kind, &a.model) {
        (MetricKind::Learned, None) => bail!("--metric learned needs --model MODEL.pt"),
        (MetricKind::Learned, Some(model)) => {
            Some(LearnedMetric::load(model, ds.meta().n_keypoints)?)
        }
        _ => None,
    };
    if kind == MetricKind::Learned && a.knn == KnnArg::Exact {
        let n = ds.node_frames().len();
        eprintln!(
            "exact learned k-nearest: {} ordered pairs through the network (18-22 s at 2,950 nodes on 2 cores; --knn screened gave the same neighbours on the demo's model in 15-19 s)",
            n * n
        );
    }
    let built = build_roadmap(
        ds.node_samples(),
        Some(ds.checksum()),
        kind,
        learned.as_ref(),
        &BuildOptions {
            knn: a.knn.into(),
            k: a.k,
            landmarks: a.landmarks,
            embedding_candidates: a.embedding_candidates,
            image_candidates: a.image_candidates,
            thin_px: a.thin_px,
            image_neighbours: a.image_neighbours,
        },
    )?;
    if let (Some(before), Some(min_px)) = (built.thinned_from, a.thin_px) {
        eprintln!(
            "thinned {before} nodes to {} (none closer than {min_px} px)",
            built.roadmap.n_nodes()
        );
    }
    Ok((built.roadmap, built.build_secs))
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
