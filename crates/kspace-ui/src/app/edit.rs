//! What a page changes between runs: the scene, the obstacles it detects,
//! the goal, the arm's start, and the plan.

use super::*;

impl App {
    /// Replaces the scene with `text` (the CLI's scene JSON) and saves it
    /// where the page's scene lives.
    ///
    /// # Errors
    /// [`UiError::BadInput`] for a malformed scene or one for another image
    /// size (the scene in use is kept); [`UiError::Conflict`] when this
    /// page does not control the robot or a run is in progress.
    pub fn put_scene(&self, client: Option<&str>, text: &str) -> Result<SceneSaved, UiError> {
        let scene = Scene::from_json(text)
            .map_err(|e| UiError::BadInput(format!("the scene was not changed: {e}")))?;
        if scene.image_size != self.image_size {
            return Err(UiError::BadInput(format!(
                "the scene was not changed: it is drawn on {}x{} images, the camera's are {}x{}",
                scene.image_size[0], scene.image_size[1], self.image_size[0], self.image_size[1]
            )));
        }
        let mut inner = self.lock();
        self.require_control(&inner, client)?;
        Self::require_idle(&inner)?;
        let saved = match &self.world.scene_path {
            Some(p) => {
                kspace_types::container::write_atomic(p, scene.to_json().as_bytes())
                    .map_err(|e| UiError::Internal(format!("cannot write {}: {e}", p.display())))?;
                Some(p.display().to_string())
            }
            None => None,
        };
        let n = scene.obstacles.len();
        inner.scene = scene;
        inner.plan = None;
        drop(inner);
        self.broadcast(&Event::Scene);
        Ok(SceneSaved {
            obstacles: n,
            saved_to: saved,
        })
    }

    /// Obstacles the camera sees now: the frame against the same frame of
    /// the world without its boxes, the arm's own pixels left out
    /// ([`obstacles_from_difference`]). Proposed, not applied.
    ///
    /// # Errors
    /// When detection fails.
    pub fn detect(&self) -> Result<Proposed, UiError> {
        let _pass = self.detect_gate.enter().map_err(UiError::TooMany)?;
        let Eyes::Sim {
            renderer, empty, ..
        } = &self.eyes
        else {
            return Err(UiError::Refused(
                "proposing obstacles compares the frame with one of the empty scene, which only the simulator renders here: take both frames with the camera and run `planner-app scene detect --frame F --empty E --out S.json`, then load S.json".into(),
            ));
        };
        let (q, observed) = {
            let inner = self.lock();
            (inner.q_rad, inner.observed.clone())
        };
        let frame = renderer.render(0, 0.0, &q, &[0.0; N_JOINTS]);
        let empty = empty.render(0, 0.0, &q, &[0.0; N_JOINTS]);
        let chain: Vec<[f64; 2]> = observed.points().collect();
        let obstacles = obstacles_from_difference(
            frame.rgb(),
            empty.rgb(),
            frame.width(),
            frame.height(),
            Some(&chain),
            &DetectConfig::default(),
        )
        .map_err(internal)?;
        Ok(Proposed { obstacles })
    }

    /// Picks the goal: `node` itself, or the node of the first roadmap
    /// whose tool tip lies nearest to the click `at`.
    ///
    /// # Errors
    /// [`UiError::Refused`] for a click farther than
    /// [`GOAL_PICK_RADIUS_PX`] from every tool tip (outside the dataset's
    /// coverage) or a node that does not exist; [`UiError::Conflict`] from
    /// a watching page.
    pub fn set_goal(&self, client: Option<&str>, pick: &GoalPick) -> Result<Goal, UiError> {
        let node = match pick {
            GoalPick::Node { node } => {
                if *node >= self.coverage.len() {
                    return Err(UiError::Refused(format!(
                        "node {node} does not exist (the roadmap has {} nodes)",
                        self.coverage.len()
                    )));
                }
                *node
            }
            GoalPick::At { x, y } => {
                if !(x.is_finite() && y.is_finite()) {
                    return Err(UiError::BadInput("the click is not a point".into()));
                }
                let d = |p: &[f64; 2]| (p[0] - x).hypot(p[1] - y);
                let Some((node, dist)) = self
                    .coverage
                    .iter()
                    .map(d)
                    .enumerate()
                    .min_by(|a, b| a.1.total_cmp(&b.1))
                else {
                    return Err(UiError::Refused("the roadmap has no nodes".into()));
                };
                if dist > GOAL_PICK_RADIUS_PX {
                    return Err(UiError::Refused(format!(
                        "({x:.0}, {y:.0}) lies outside the dataset's coverage: the nearest recorded tool tip is {dist:.0} px away (at most {GOAL_PICK_RADIUS_PX:.0}); pick a goal among the grey dots"
                    )));
                }
                node
            }
        };
        let mut inner = self.lock();
        self.require_control(&inner, client)?;
        // The run in progress servoes to the goal it was planned for.
        Self::require_idle(&inner)?;
        inner.goal = Some(node);
        drop(inner);
        self.broadcast(&Event::Goal);
        let keypoints = self.node_points(node).unwrap_or_default();
        Ok(Goal { node, keypoints })
    }

    /// Places the simulated arm at `node`'s recorded joints (the
    /// simulator's own shortcut; a real arm would have to be driven there).
    ///
    /// # Errors
    /// A node without joints or out of range; a watching page; a run in
    /// progress.
    pub fn place(&self, client: Option<&str>, node: usize) -> Result<Placed, UiError> {
        if let Some(w) = self.rig() {
            return Err(UiError::Refused(format!(
                "the page places only the simulated arm: move {} there yourself (in Desk's guiding mode, say); the page plans from where the camera sees it",
                w.robot
            )));
        }
        let q = {
            let rms = self.roadmaps.lock().map_err(internal)?;
            let Some(n) = rms.first().and_then(|r| r.roadmap.nodes().get(node)) else {
                return Err(UiError::Refused(format!(
                    "node {node} does not exist (the roadmap has {} nodes)",
                    self.coverage.len()
                )));
            };
            let Some(q) = &n.joints_rad else {
                return Err(UiError::Refused(format!(
                    "node {node} has no recorded joint angles"
                )));
            };
            Vec::<f64>::from(q.clone())
        };
        {
            let inner = self.lock();
            self.require_control(&inner, client)?;
            Self::require_idle(&inner)?;
        }
        let (observed, q_rad) = self.look(&q)?;
        let mut inner = self.lock();
        Self::require_idle(&inner)?;
        inner.moving_q = q;
        inner.q_rad = q_rad;
        inner.qdot_rad_s = vec![0.0; inner.moving_q.len()];
        inner.observed = observed;
        inner.lost_sight = false;
        inner.plan = None;
        drop(inner);
        self.broadcast(&Event::Moved);
        Ok(Placed { placed_at: node })
    }

    /// Plans from the arm's observed state to the goal on roadmap
    /// `roadmap`, among the scene's obstacles.
    ///
    /// # Errors
    /// No goal yet, no such roadmap, no path (the reason as the planner
    /// words it), a watching page, a run in progress.
    pub fn plan(&self, client: Option<&str>, roadmap: usize) -> Result<PlanView, UiError> {
        {
            let inner = self.lock();
            self.require_control(&inner, client)?;
            Self::require_idle(&inner)?;
        }
        // On a rig, from what the camera sees now.
        self.look_again()?;
        let (scene, from, goal) = {
            let inner = self.lock();
            self.require_control(&inner, client)?;
            Self::require_idle(&inner)?;
            Self::require_seen(&inner)?;
            let Some(goal) = inner.goal else {
                return Err(UiError::Refused(
                    "pick a goal first (click near a grey dot)".into(),
                ));
            };
            (inner.scene.clone(), inner.observed.clone(), goal)
        };
        let checker = self.checker(&scene)?;
        let rms = self.roadmaps.lock().map_err(internal)?;
        let Some(r) = rms.get(roadmap) else {
            return Err(UiError::BadInput(format!(
                "roadmap {roadmap} does not exist ({} loaded)",
                rms.len()
            )));
        };
        // The goal is a node of the first roadmap; another roadmap of the
        // same dataset has it under the same id, any other gets its state.
        let goal_state = rms
            .first()
            .and_then(|f| f.roadmap.nodes().get(goal))
            .map(|n| n.image.clone())
            .ok_or_else(|| internal("the goal node vanished"))?;
        let goal_end = if r
            .roadmap
            .nodes()
            .get(goal)
            .is_some_and(|n| n.image == goal_state)
        {
            Endpoint::Node(goal)
        } else {
            Endpoint::State(Sample::from(goal_state))
        };
        let mut cache = r.roadmap.edge_cache();
        let t0 = Instant::now();
        let found = r
            .roadmap
            .query(
                &Endpoint::State(Sample::from(from.clone())),
                &goal_end,
                r.metric.as_dyn(),
                &checker,
                &mut cache,
            )
            .map_err(|e| UiError::Refused(format!("no path on {}: {e}", r.name)))?;
        let planning_ms = t0.elapsed().as_secs_f64() * 1e3;
        let nodes = r.roadmap.nodes();
        let tip = |i: usize| nodes[i].image.points().last().unwrap_or([0.0, 0.0]);
        let checked = r
            .roadmap
            .checked_edges(&cache)
            .map_err(internal)?
            .into_iter()
            .take(MAX_DRAWN_EDGES)
            .map(|(a, b, hit)| {
                let (p, q) = (tip(a), tip(b));
                [p[0], p[1], q[0], q[1], f64::from(u8::from(hit))]
            })
            .collect();
        let view = PlanView {
            id: crate::security::secret().map_err(UiError::Internal)?,
            roadmap,
            goal,
            waypoints: found
                .states
                .iter()
                .map(|s| s.image.points().collect())
                .collect(),
            nodes: found
                .steps
                .iter()
                .map(|s| match s {
                    PathStep::Node(n) => Some(*n),
                    _ => None,
                })
                .collect(),
            cost: found.cost,
            edges_checked: found.edges_checked,
            nodes_checked: found.nodes_checked,
            edges_invalidated: found.edges_invalidated,
            searches: found.searches,
            planning_ms,
            checked,
            from,
        };
        drop(rms);
        let mut inner = self.lock();
        Self::require_idle(&inner)?;
        inner.plan = Some(view.clone());
        drop(inner);
        self.broadcast(&Event::Plan);
        Ok(view)
    }
}
