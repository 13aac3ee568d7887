//! The study's planning queries on their own, for timing the planner:
//! exactly the trials [`crate::paper::run`] plans (its roadmaps, its scenes
//! as the planner sees them: the arm's width, the margins, the table), and
//! cluttered scenes with obstacles where the arm moves.

use crate::error::{Result, StudyError};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use collision_polygon::{CheckMode, Obstacle, PolygonChecker, Scene, Shape};
use kspace_types::Sample;
use lazy_prm::{Endpoint, PathResult, PrmError, Roadmap};

use crate::paper::{
    Group, Inputs, MetricKind, Prepared, Progress, StudyConfig, metric_of, prepare, roadmap_of,
};

/// The study's roadmaps, scenes and trials, without the servoing.
pub struct StudyQueries {
    p: Prepared,
}

/// One planning query.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Query {
    /// Its scene's index ([`StudyQueries::scene_name`]).
    pub scene: usize,
    /// Its table; `None` for a cluttered scene.
    pub group: Option<Group>,
    /// Start node.
    pub start: usize,
    /// Goal node.
    pub goal: usize,
}

/// How a query's start and goal are given to the planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoints {
    /// As roadmap nodes (the study's way).
    Nodes,
    /// As states joined to their k nearest nodes (a camera's way).
    States,
}

impl StudyQueries {
    /// Builds the study's roadmaps and scenes and draws its trials as
    /// [`crate::paper::run`] would for `cfg`.
    ///
    /// # Errors
    /// As [`crate::paper::run`] before its first plan.
    pub fn new(cfg: &StudyConfig, inputs: &Inputs, progress: &dyn Progress) -> Result<Self> {
        let mut p = prepare(cfg, inputs, progress)?;
        for (kind, rm) in &mut p.roadmaps {
            if *kind == MetricKind::Learned {
                // As planner-app does, for state endpoints.
                rm.set_insertion_candidates(Some(512));
            }
        }
        Ok(Self { p })
    }

    /// The trials that plan on a roadmap, in the study's order.
    pub fn trials(&self) -> Vec<Query> {
        self.p
            .trials
            .iter()
            .map(|t| Query {
                scene: t.world,
                group: Some(t.group),
                start: t.start,
                goal: t.goal,
            })
            .collect()
    }

    /// A scene's name.
    pub fn scene_name(&self, scene: usize) -> &str {
        self.p.worlds.get(scene).map_or("cluttered", |w| &w.name)
    }

    /// The roadmap nodes.
    pub fn nodes(&self) -> &[Sample] {
        &self.p.nodes
    }

    /// A roadmap.
    pub fn roadmap(&self, kind: MetricKind) -> &Roadmap<Sample> {
        roadmap_of(&self.p.roadmaps, kind)
    }

    /// Plans `q` on the `kind` roadmap with a fresh edge cache, as the
    /// study does; cluttered queries take their checker from `clutter`.
    ///
    /// # Errors
    /// The planner's.
    pub fn plan(
        &self,
        q: &Query,
        kind: MetricKind,
        endpoints: Endpoints,
        clutter: &[PolygonChecker],
    ) -> Result<PathResult<Sample>, PrmError> {
        let checker = match self.p.worlds.get(q.scene) {
            Some(w) => &w.checker,
            None => &clutter[q.scene - self.p.worlds.len()],
        };
        let rm = self.roadmap(kind);
        let (s, g) = match endpoints {
            Endpoints::Nodes => (Endpoint::Node(q.start), Endpoint::Node(q.goal)),
            Endpoints::States => (
                Endpoint::State(self.p.nodes[q.start].clone()),
                Endpoint::State(self.p.nodes[q.goal].clone()),
            ),
        };
        rm.query(
            &s,
            &g,
            metric_of(kind, &self.p.learned),
            checker,
            &mut rm.edge_cache(),
        )
    }

    /// `n_scenes` cluttered scenes of `n_obstacles` obstacles each, placed
    /// on the arm's links in randomly drawn dataset poses (so inside the
    /// workspace the arm sweeps), discs and rotated rectangles 20-60 px
    /// across, with the study's arm width and margin; and in each
    /// `pairs` start/goal nodes clear of them and at least 1 rad apart.
    /// Returns the checkers (index a query's `scene` minus the study's
    /// scene count) and the queries. Deterministic for `seed`.
    ///
    /// # Errors
    /// When scenes this cluttered keep admitting too few pairs.
    pub fn cluttered(
        &self,
        n_scenes: usize,
        n_obstacles: usize,
        pairs: usize,
        seed: u64,
    ) -> Result<(Vec<PolygonChecker>, Vec<Query>)> {
        let nodes = &self.p.nodes;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let margin = self
            .p
            .worlds
            .first()
            .map_or(10.0, |w| w.scene.safety_margin_px);
        let (mut checkers, mut queries) = (Vec::new(), Vec::new());
        let mut attempts = 0;
        while checkers.len() < n_scenes {
            let obstacles = (0..n_obstacles)
                .map(|_| {
                    let pose = &nodes[rng.random_range(0..nodes.len())].image;
                    let i = rng.random_range(1..pose.n_keypoints());
                    let (a, b) = (pose.point(i - 1), pose.point(i));
                    let t: f64 = rng.random();
                    let center = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
                    let size = rng.random_range(20.0..60.0);
                    let shape = if rng.random_bool(0.5) {
                        Shape::Circle {
                            center,
                            radius: size / 2.0,
                        }
                    } else {
                        Shape::Rectangle {
                            center,
                            size: [size, rng.random_range(20.0..60.0)],
                            angle_deg: rng.random_range(0.0..180.0),
                        }
                    };
                    Obstacle {
                        shape,
                        margin_px: None,
                        name: None,
                    }
                })
                .collect();
            let scene = Scene {
                image_size: [640, 480],
                safety_margin_px: margin,
                obstacles,
            };
            let checker = PolygonChecker::new(&scene, CheckMode::Swept)?
                .with_body_radii(self.p.body_radii_px.clone())?;
            let free: Vec<usize> = (0..nodes.len())
                .filter(|&i| !checker.state_hits(&nodes[i].image, 0.0))
                .collect();
            tracing::debug!(free = free.len(), "cluttered scene drawn");
            let scene_idx = self.p.worlds.len() + checkers.len();
            let mut found = 0;
            for _ in 0..10_000 {
                if found == pairs {
                    break;
                }
                if free.len() < 2 {
                    break;
                }
                let (s, g) = (
                    free[rng.random_range(0..free.len())],
                    free[rng.random_range(0..free.len())],
                );
                let far = match (&nodes[s].joints_rad, &nodes[g].joints_rad) {
                    (Some(a), Some(b)) => a.distance(b).unwrap_or(0.0) >= 1.0,
                    _ => s != g,
                };
                if far {
                    queries.push(Query {
                        scene: scene_idx,
                        group: None,
                        start: s,
                        goal: g,
                    });
                    found += 1;
                }
            }
            if found < pairs {
                // Too cluttered for this many pairs: draw the scene again.
                queries.truncate(queries.len() - found);
                attempts += 1;
                if attempts > 100 * n_scenes.max(1) {
                    return Err(StudyError::Config(format!(
                        "{n_obstacles} obstacles leave too few free poses for {pairs} pairs a scene"
                    )));
                }
                continue;
            }
            checkers.push(checker);
        }
        Ok((checkers, queries))
    }
}
