//! `planner-app plan`: a lazy query on a roadmap in a scene.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use collision_polygon::{CheckMode, PolygonChecker, Scene};
use kspace_types::Sample;
use lazy_prm::{PathFile, Roadmap};

use crate::common::{AnyMetric, endpoint};
use crate::draw;

/// The edge test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum CheckKind {
    /// The swept region of every body segment (conservative).
    Swept,
    /// The authors' cheaper segment test (weaker).
    Segments,
}

impl From<CheckKind> for CheckMode {
    fn from(k: CheckKind) -> Self {
        match k {
            CheckKind::Swept => CheckMode::Swept,
            CheckKind::Segments => CheckMode::Segments,
        }
    }
}

/// What a query is asked on: the roadmap, the scene and how edges are
/// checked in it, the learned model for a learned roadmap (`plan` and
/// `run` share these).
#[derive(Debug, Args)]
pub struct QueryArgs {
    /// The roadmap file.
    #[arg(long)]
    pub roadmap: PathBuf,
    /// The scene (obstacles in pixels, JSON).
    #[arg(long)]
    pub scene: PathBuf,
    /// The learned model, for a learned roadmap.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// The edge test.
    #[arg(long, value_enum, default_value_t = CheckKind::Swept)]
    pub check: CheckKind,
    /// The arm's radius around each segment of its keypoint chain, pixels
    /// (comma-separated, one a segment; `dataset body-width` measures them):
    /// every obstacle grows by its margin plus the segment's radius, so the
    /// whole arm, not only the chain, keeps clear. Default: a chain of zero
    /// width.
    #[arg(long, value_delimiter = ',')]
    pub body_radii_px: Vec<f64>,
}

/// A loaded [`QueryArgs`]: the roadmap, the scene and its edge checker
/// (checked against the roadmap's keypoint chain).
pub struct Query {
    pub rm: Roadmap<Sample>,
    pub scene: Scene,
    pub checker: PolygonChecker,
}

impl QueryArgs {
    /// The files a command must not write over.
    pub fn inputs(&self) -> [Option<&Path>; 3] {
        [
            Some(&self.roadmap),
            Some(&self.scene),
            self.model.as_deref(),
        ]
    }

    /// Loads the roadmap and the scene, and builds the edge checker.
    ///
    /// # Errors
    /// A file that cannot be read, or a checker that does not fit the
    /// roadmap's chain.
    pub fn load(&self) -> Result<Query> {
        let rm = crate::common::load_roadmap(&self.roadmap)?;
        let scene = Scene::load(&self.scene)?;
        let checker = PolygonChecker::new(&scene, self.check.into())?
            .with_body_radii(self.body_radii_px.clone())?;
        checker.check_chain(rm.n_keypoints())?;
        Ok(Query { rm, scene, checker })
    }

    /// The roadmap's metric (`--model` for a learned one), warmed up.
    ///
    /// # Errors
    /// The model is missing or does not fit the roadmap.
    pub fn metric(&self, rm: &Roadmap<Sample>) -> Result<AnyMetric> {
        let metric = AnyMetric::for_roadmap(rm, self.model.as_deref())?;
        rm.warm_up(metric.as_dyn())?;
        Ok(metric)
    }
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Roadmap, scene, edge test.
    #[command(flatten)]
    pub query: QueryArgs,
    /// Start: a node id, or a JSON file with an image state.
    #[arg(long)]
    pub start: String,
    /// Goal: a node id, or a JSON file with an image state.
    #[arg(long)]
    pub goal: String,
    /// The path file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Also draw the plan.
    #[arg(long)]
    pub png: Option<PathBuf>,
}

pub fn run(a: &PlanArgs) -> Result<()> {
    let mut inputs = a.query.inputs().to_vec();
    inputs.extend([Some(Path::new(&a.start)), Some(Path::new(&a.goal))]);
    crate::common::refuse_overwriting_inputs(&inputs, &[Some(&a.out), a.png.as_deref()])?;
    let Query { rm, scene, checker } = a.query.load()?;
    let metric = a.query.metric(&rm)?;
    let start = endpoint(&a.start, &rm).context("--start")?;
    let goal = endpoint(&a.goal, &rm).context("--goal")?;
    let t = Instant::now();
    let path = rm.query(
        &start,
        &goal,
        metric.as_dyn(),
        &checker,
        &mut rm.edge_cache(),
    )?;
    let secs = t.elapsed().as_secs_f64();
    let file = PathFile::new(rm.metric_name(), &path, secs);
    file.write(&a.out)?;
    outln!(
        "{} waypoints, cost {:.4} ({}), {} edges checked, {} invalidated, {} searches, {:.2} ms",
        path.states.len(),
        path.cost,
        rm.metric_name(),
        path.edges_checked,
        path.edges_invalidated,
        path.searches,
        secs * 1e3
    );
    outln!("wrote {}", a.out.display());
    if let Some(png) = &a.png {
        let tips: Vec<[f64; 2]> = rm
            .nodes()
            .iter()
            .filter_map(|n| n.image.points().last())
            .collect();
        let states: Vec<_> = path.states.iter().map(|s| s.image.clone()).collect();
        let title = format!(
            "{} roadmap: {} waypoints, cost {:.3}",
            rm.metric_name(),
            states.len(),
            path.cost
        );
        draw::plan_png(png, &scene, &tips, &states, &title)?;
        outln!("wrote {}", png.display());
    }
    Ok(())
}
