//! The lazy query: A* over unchecked edges, checking only the path found,
//! dropping what collides and searching again. The edge and node verdicts
//! a scene keeps are in `cache`, one query's context (its endpoints joined
//! as two more vertices, and the eager search) in `context`, Lifelong
//! Planning A* with its queue and per-vertex values in `lpa`.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use kspace_types::{AsImageState, EdgeChecker, Metric, select_k_smallest};

use crate::landmarks::GoalBounds;
use crate::roadmap::{Adjacency, SearchView};
use crate::{NoPathReason, PrmError, Roadmap};

mod cache;
mod context;
mod lpa;

pub use cache::EdgeCache;
use cache::*;
use context::*;
pub(crate) use lpa::DEFAULT_REPAIR_FACTOR;
use lpa::*;

/// A query's start or goal: a roadmap node, or any state (joined to its k
/// nearest nodes under the roadmap's metric).
#[derive(Debug, Clone, PartialEq)]
pub enum Endpoint<S> {
    /// Node id in the roadmap.
    Node(usize),
    /// An arbitrary state.
    State(S),
}

/// One step of a path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathStep {
    /// The query's start state (when it was not a roadmap node).
    Start,
    /// A roadmap node.
    Node(usize),
    /// The query's goal state (when it was not a roadmap node).
    Goal,
}

/// A collision-free path and what finding it cost.
#[derive(Debug, Clone, PartialEq)]
pub struct PathResult<S> {
    /// The steps from start to goal.
    pub steps: Vec<PathStep>,
    /// The state at each step.
    pub states: Vec<S>,
    /// Sum of the edge weights.
    pub cost: f64,
    /// Edge collision checks made by this query.
    pub edges_checked: usize,
    /// Node (state) collision checks made by this query: a node in
    /// collision drops all its edges at once.
    pub nodes_checked: usize,
    /// Edges this query found in collision.
    pub edges_invalidated: usize,
    /// Graph searches run (a repair dropped for a search from scratch
    /// counts, and so does that search).
    pub searches: usize,
    /// Repairs dropped for a search from scratch
    /// ([`Roadmap::set_repair_factor`]).
    pub restarts: usize,
}

/// Which end of a query a state is, so which way the edges that join it
/// to the roadmap run ([`Roadmap::state_neighbours`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JoinSide {
    /// Edges from the state to the nodes.
    Start,
    /// Edges from the nodes to the state.
    Goal,
}

impl<S: AsImageState + Clone> Roadmap<S> {
    /// A fresh edge cache for a new scene (for the scenes after it,
    /// [`EdgeCache::clear`] saves allocating another).
    pub fn edge_cache(&self) -> EdgeCache {
        EdgeCache {
            status: vec![UNKNOWN; self.graph.edge_count()],
            nodes: vec![UNKNOWN; self.nodes.len()],
            touched: None,
            vertices: Vertices::default(),
            marks: Marks::default(),
        }
    }

    /// The roadmap edges `cache` has collision-checked, as `(from, to,
    /// collides)` in edge order (a drawing of what a lazy query looked at).
    /// Edges to and from a query's own start or goal state are not roadmap
    /// edges and are not listed.
    ///
    /// # Errors
    /// [`PrmError::Build`] when `cache` was made for another roadmap.
    pub fn checked_edges(&self, cache: &EdgeCache) -> Result<Vec<(usize, usize, bool)>, PrmError> {
        self.check_cache(cache)?;
        // The cache keeps edges by their slot in the search rows.
        let rows = self.adjacency();
        let mut by_edge = vec![UNKNOWN; cache.status.len()];
        for (slot, &s) in cache.status.iter().enumerate() {
            by_edge[rows.graph_edge(slot)] = s;
        }
        Ok(self
            .edges()
            .zip(&by_edge)
            .filter(|(_, s)| **s != UNKNOWN)
            .map(|((a, b, _), s)| (a, b, *s == INVALID))
            .collect())
    }

    fn check_endpoint(&self, e: &Endpoint<S>) -> Result<(), PrmError> {
        match e {
            Endpoint::Node(idx) if *idx >= self.nodes.len() => Err(PrmError::NodeOutOfRange {
                idx: *idx,
                n_nodes: self.nodes.len(),
            }),
            Endpoint::State(s) if s.image_state().n_keypoints() != self.n_keypoints => {
                Err(PrmError::KeypointCountMismatch {
                    expected: self.n_keypoints,
                    found: s.image_state().n_keypoints(),
                })
            }
            _ => Ok(()),
        }
    }

    fn context<'a>(
        &'a self,
        start: &'a Endpoint<S>,
        goal: &'a Endpoint<S>,
        metric: &'a dyn Metric<S>,
        use_heuristic: bool,
    ) -> Result<Ctx<'a, S>, PrmError> {
        self.check_endpoint(start)?;
        self.check_endpoint(goal)?;
        let n = self.nodes.len();
        let (rows, view) = (self.adjacency(), self.search_view());
        // Node ids to search positions (the start and goal states keep
        // theirs).
        let rank = |v: usize| if v < n { rows.rank(v) } else { v };
        let (start_v, start_state) = match start {
            Endpoint::Node(i) => (rank(*i), &self.nodes[*i]),
            Endpoint::State(s) => (n, s),
        };
        let (goal_v, goal_state) = match goal {
            Endpoint::Node(i) => (rank(*i), &self.nodes[*i]),
            Endpoint::State(s) => (n + 1, s),
        };
        let bad = |value: f64, from: usize, to: usize| PrmError::BadDistance {
            metric: metric.name().to_owned(),
            value,
            from,
            to,
        };
        let mut start_out = Vec::new();
        if let Endpoint::State(s) = start {
            let mut candidates = self.join_candidates(s, metric, JoinSide::Start)?;
            if let Endpoint::State(g) = goal {
                candidates.push((n + 1, metric.distance(s, g)?));
            }
            start_out = select_k_smallest(candidates, self.k);
            if let Some(&(v, w)) = start_out
                .iter()
                .find(|(_, w)| !(w.is_finite() && *w >= 0.0))
            {
                return Err(bad(w, n, v));
            }
            for (v, _) in &mut start_out {
                *v = rank(*v);
            }
        }
        let mut goal_in = HashMap::new();
        if let Endpoint::State(g) = goal {
            let candidates = self.join_candidates(g, metric, JoinSide::Goal)?;
            for (u, w) in select_k_smallest(candidates, self.k) {
                if !(w.is_finite() && w >= 0.0) {
                    return Err(bad(w, u, n + 1));
                }
                goal_in.insert(rank(u), w);
            }
        }
        let goal_bounds = match (&view.landmarks, goal) {
            (Some(lm), _) if !use_heuristic || lm.len() == 0 => None,
            (Some(lm), Endpoint::Node(_)) => Some(lm.goal_node(goal_v)),
            (Some(lm), Endpoint::State(_)) => {
                Some(lm.goal_state(goal_in.iter().map(|(&u, &w)| (u, w))))
            }
            (None, _) => None,
        };
        Ok(Ctx {
            rm: self,
            rows,
            view,
            start: start_v,
            goal: goal_v,
            start_state,
            goal_state,
            start_out,
            goal_in,
            virtual_status: HashMap::new(),
            metric_bound: (use_heuristic && metric.is_true_metric()).then_some(metric),
            goal_bounds,
        })
    }

    /// The `k` nodes a start (or goal) state joins, as `(node, distance)`
    /// from the state (or to it), ascending by distance then node: the
    /// edges a query adds for it (less, for a start, a goal state nearer
    /// than its k-th node).
    ///
    /// # Errors
    /// [`PrmError::KeypointCountMismatch`] for a state of another keypoint
    /// count; [`PrmError::Metric`] when the metric fails;
    /// [`PrmError::BadDistance`] for a distance selected that is negative
    /// or not a finite number.
    pub fn state_neighbours(
        &self,
        state: &S,
        metric: &dyn Metric<S>,
        side: JoinSide,
    ) -> Result<Vec<(usize, f64)>, PrmError> {
        let found = state.image_state().n_keypoints();
        if found != self.n_keypoints {
            return Err(PrmError::KeypointCountMismatch {
                expected: self.n_keypoints,
                found,
            });
        }
        let n = self.nodes.len();
        let near = select_k_smallest(self.join_candidates(state, metric, side)?, self.k);
        if let Some(&(v, w)) = near.iter().find(|(_, w)| !(w.is_finite() && *w >= 0.0)) {
            let (from, to) = match side {
                JoinSide::Start => (n, v),
                JoinSide::Goal => (v, n + 1),
            };
            return Err(PrmError::BadDistance {
                metric: metric.name().to_owned(),
                value: w,
                from,
                to,
            });
        }
        Ok(near)
    }

    /// `(node, distance)` pairs, by node id, from (`JoinSide::Start`) or to
    /// `s`, among which lie the `k` nodes nearest `s` with their ties: the
    /// pairs a state endpoint's join selects from.
    ///
    /// * With [`Roadmap::set_insertion_candidates`]: the nodes nearest in
    ///   image space, as many as set.
    /// * Else for a metric with an [`Metric::image_lower_bound`] `c`: the
    ///   k nodes nearest in image space give a k-th distance `d`; every
    ///   node whose distance can be at most `d` lies within `d / c` in
    ///   image space, and those are all evaluated. Exactly the selection
    ///   of a scan of every node, for a few dozen evaluations.
    /// * Else every node.
    fn join_candidates(
        &self,
        s: &S,
        metric: &dyn Metric<S>,
        side: JoinSide,
    ) -> Result<Vec<(usize, f64)>, PrmError> {
        let n = self.nodes.len();
        let distances = |ids: Vec<usize>| -> Result<Vec<(usize, f64)>, PrmError> {
            let states = self.states_of(&ids);
            let d = match side {
                JoinSide::Start => metric.distances_from(s, &states)?,
                JoinSide::Goal => metric.distances_to(&states, s)?,
            };
            Ok(ids.into_iter().zip(d).collect())
        };
        if let Some(m) = self.insertion_candidates.filter(|&m| m < n) {
            return distances(self.image_nearest(s, m));
        }
        if let Some(c) = metric
            .image_lower_bound()
            .filter(|c| c.is_finite() && *c > 0.0)
            && self.k < n
        {
            let near = distances(self.image_nearest(s, self.k))?;
            let kth = near.iter().fold(0.0f64, |m, &(_, d)| m.max(d));
            // A distance that is not a number or infinite: the scan below
            // reports it, or finds the nodes it did not rule out.
            if near.iter().all(|(_, d)| d.is_finite()) {
                // The margin covers the rounding of both distances. The
                // k evaluated stay candidates, so a bad value among them
                // is reported even by a metric that breaks its bound.
                let radius = kth / c * (1.0 + 1e-9) + 1e-9;
                let a = s.image_state().as_flat();
                let mut more = self.image_index().within(a, radius);
                more.retain(|i| !near.iter().any(|&(j, _)| j == *i));
                let mut all = distances(more)?;
                all.extend(near);
                return Ok(all);
            }
        }
        let all = match side {
            JoinSide::Start => metric.distances_from(s, &self.nodes)?,
            JoinSide::Goal => metric.distances_to(&self.nodes, s)?,
        };
        Ok(all.into_iter().enumerate().collect())
    }

    /// The `m` nodes nearest `s` in image space, ascending by squared
    /// distance then id: the answer of a scan of every node. For `m` a
    /// sixteenth of the nodes or more it is that scan, over the k-d tree's
    /// rows; else through the tree (its `m`-th distance bounds a radius,
    /// whose nodes are ranked as the scan would rank them). At 2,954 nodes
    /// the tree's 512 nearest took longer than the scan.
    fn image_nearest(&self, s: &S, m: usize) -> Vec<usize> {
        let a = s.image_state().as_flat();
        let tree = self.image_index();
        let mut top = kspace_types::TopK::new(m);
        if m.saturating_mul(16) >= tree.len() {
            for i in 0..tree.len() {
                top.push(i, kspace_types::squared_distance(a, tree.row(i)));
            }
        } else {
            let Some(&(_, mth)) = tree.nearest(a, m, None).last() else {
                return Vec::new();
            };
            for i in tree.within(a, mth * (1.0 + 1e-9) + 1e-9) {
                top.push(i, kspace_types::squared_distance(a, tree.row(i)));
            }
        }
        top.into_sorted().into_iter().map(|(i, _)| i).collect()
    }

    /// Builds now what a loaded roadmap's first query would otherwise
    /// build inside it: the compressed edge rows in search order, the
    /// search's copy of the states and landmark values, the k-d tree of
    /// the nodes' image states and the weak components (about 1 s at
    /// 295,000 nodes, a few milliseconds at 3,000). The first query then
    /// costs what every other one does. A built roadmap has most of these
    /// already; calling it again costs nothing.
    pub fn prepare_queries(&self) {
        let _ = self.search_view();
        let _ = self.image_index();
        let _ = self.components();
    }

    /// [`Roadmap::prepare_queries`], then one query among no obstacles,
    /// from node 0's state to the middle node, under `metric`: the code
    /// and data every query touches (the k-d tree's join, the metric's
    /// first pass, the search's buffers) are warm when the first real query
    /// comes, which then takes what the others do (the image roadmap's
    /// first `plan` at 2,954 nodes: 0.53-0.71 ms without it, 0.40 ms with).
    ///
    /// # Errors
    /// The metric's error on the roadmap's own states.
    pub fn warm_up(&self, metric: &dyn Metric<S>) -> Result<(), PrmError> {
        self.prepare_queries();
        let Some(first) = self.nodes.first() else {
            return Ok(());
        };
        let start = Endpoint::State(first.clone());
        let goal = Endpoint::Node(self.nodes.len() / 2);
        match self.query(&start, &goal, metric, &NoObstacles, &mut self.edge_cache()) {
            Ok(_) | Err(PrmError::NoPath { .. }) => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// The k-d tree of the nodes' image states, built with the roadmap or
    /// by a loaded one's first query with a start or goal state (about
    /// 0.2 s at 295,000 nodes), or by [`Roadmap::prepare_queries`].
    pub(crate) fn image_index(&self) -> &kspace_types::KdTree {
        self.image_index.get_or_init(|| {
            let dim = 2 * self.n_keypoints;
            let mut flat = Vec::with_capacity(dim * self.nodes.len());
            for node in &self.nodes {
                flat.extend_from_slice(node.image_state().as_flat());
            }
            kspace_types::KdTree::new(flat, dim.max(1))
        })
    }

    fn states_of(&self, ids: &[usize]) -> Vec<S> {
        ids.iter().map(|&i| self.nodes[i].clone()).collect()
    }

    fn check_cache(&self, cache: &EdgeCache) -> Result<(), PrmError> {
        if cache.status.len() == self.graph.edge_count() {
            Ok(())
        } else {
            Err(PrmError::Build(format!(
                "edge cache holds {} edges, the roadmap has {}: it was made for another roadmap",
                cache.status.len(),
                self.graph.edge_count()
            )))
        }
    }

    fn endpoints_free<C: EdgeChecker<S>>(
        &self,
        ctx: &Ctx<'_, S>,
        checker: &C,
    ) -> Result<(), PrmError> {
        let free = |s: &S| {
            checker
                .state_free(s)
                .map_err(|e| PrmError::Checker(Box::new(e)))
        };
        let reason = if !free(ctx.start_state)? {
            NoPathReason::StartInCollision
        } else if !free(ctx.goal_state)? {
            NoPathReason::GoalInCollision
        } else {
            return Ok(());
        };
        Err(PrmError::NoPath {
            reason,
            edges_checked: 0,
            edges_invalidated: 0,
        })
    }

    /// Whether the start and the goal may be joined through free nodes
    /// and edges not known to collide: a walk from each end (its node, or
    /// its state's neighbours; the goal's backwards), nodes checked as
    /// they are reached, the end with the smaller frontier going next.
    /// `true` when the two walks meet: the search follows. `false` when
    /// one end's region runs out first: no path, proved at the cost of
    /// about the smaller region, with neither a heap nor distances. (The search
    /// alone would have had to exhaust the start's region, however large:
    /// at 295,000 nodes this took the mean query without a path from 42 to
    /// 16 ms, and cost those with one about half again.)
    fn free_nodes_join<C: EdgeChecker<S>>(
        &self,
        ctx: &Ctx<'_, S>,
        checker: &C,
        cache: &mut EdgeCache,
        nodes_checked: &mut usize,
    ) -> Result<bool, PrmError> {
        if ctx.ends_joined() {
            return Ok(true);
        }
        let mut free = |v: usize, cache: &mut EdgeCache| {
            cache.node_free(v, &ctx.view.states[v], checker, nodes_checked)
        };
        let mut marks = std::mem::take(&mut cache.marks);
        let ends = marks.reset(ctx.n());
        // Per end: its mark and the nodes reached and free whose edges are
        // still to walk. A colliding node is never marked (its status
        // says enough), so meeting on a mark is meeting on free nodes.
        let mut sides = [(ends.0, Vec::new()), (ends.1, Vec::new())];
        let mut joined = None;
        for (i, seeds) in [ctx.start_nodes(), ctx.goal_nodes()]
            .into_iter()
            .enumerate()
        {
            for v in seeds {
                let mark = marks.get(v);
                if mark == sides[i].0 || !free(v, cache)? {
                    continue;
                }
                if mark == sides[1 - i].0 {
                    joined = Some(true);
                }
                marks.set(v, sides[i].0);
                sides[i].1.push(v);
            }
        }
        let adjacency = ctx.rows;
        while joined.is_none() {
            // The end with fewer nodes waiting is likelier to run out soon
            // (this beat taking turns by nodes walked: 16 against 21 ms a
            // query without a path at 295,000 nodes).
            let i = usize::from(sides[1].1.len() < sides[0].1.len());
            let (mine, theirs) = (sides[i].0, sides[1 - i].0);
            let Some(u) = sides[i].1.pop() else {
                joined = Some(false);
                break;
            };
            let row = if i == 0 {
                adjacency.out(u)
            } else {
                adjacency.inc(u)
            };
            // Rows run by search position, so the last pushed, walked
            // next, is the neighbour nearest the breadth-first order's
            // root: both ends head for the same region and meet sooner.
            // At 295,247 nodes the 35 queries with a path walked 143,000
            // nodes in all; 643,000 taking the farthest from the root
            // first, 1,045,000 in the graph's own row order.
            for arc in row.iter().rev() {
                let v = arc.node as usize;
                let mark = marks.get(v);
                if mark == mine || cache.status[arc.edge as usize] == INVALID || !free(v, cache)? {
                    continue;
                }
                if mark == theirs {
                    joined = Some(true);
                    break;
                }
                marks.set(v, mine);
                sides[i].1.push(v);
            }
        }
        cache.marks = marks;
        Ok(joined == Some(true))
    }

    fn finish(ctx: &Ctx<'_, S>, vertices: &[usize]) -> (Vec<PathStep>, Vec<S>) {
        let n = ctx.n();
        let steps = vertices
            .iter()
            .map(|&v| match v {
                v if v == n => PathStep::Start,
                v if v == n + 1 => PathStep::Goal,
                v => PathStep::Node(ctx.rows.id(v)),
            })
            .collect();
        let states = vertices.iter().map(|&v| ctx.state(v).clone()).collect();
        (steps, states)
    }

    /// The paper's lazy query (Algorithm 2): search, check the path's
    /// unchecked nodes and edges, drop those that collide, search again;
    /// until a path is entirely valid.
    ///
    /// The search is A* under the roadmap's landmark lower bounds
    /// ([`Roadmap::set_landmarks`]) and, for a true metric, the metric's
    /// distance to the goal; with neither, Dijkstra. Either way the path
    /// is the shortest collision-free one. The checker must be
    /// consistent: an edge from or to a state that is not free is not
    /// free ([`EdgeChecker`]).
    ///
    /// `metric` must be the one the roadmap was built with; it joins
    /// arbitrary start/goal states and gives the A* heuristic.
    ///
    /// # Errors
    /// [`PrmError::NoPath`] with the reason (start or goal in collision,
    /// disconnected, every route blocked); [`PrmError::NodeOutOfRange`],
    /// [`PrmError::KeypointCountMismatch`] for bad endpoints; metric and
    /// checker failures.
    pub fn query<C: EdgeChecker<S>>(
        &self,
        start: &Endpoint<S>,
        goal: &Endpoint<S>,
        metric: &dyn Metric<S>,
        checker: &C,
        cache: &mut EdgeCache,
    ) -> Result<PathResult<S>, PrmError> {
        // Debug, not info: a study makes thousands.
        let _span = tracing::debug_span!("query", metric = metric.name()).entered();
        self.check_cache(cache)?;
        let mut ctx = self.context(start, goal, metric, true)?;
        self.endpoints_free(&ctx, checker)?;
        let n = ctx.n();
        for v in [ctx.start, ctx.goal] {
            if v < n {
                cache.set_node(v, VALID);
            }
        }
        // Most queries without a path end here, at the cost of the
        // smaller end's free region (`free_nodes_join`).
        let mut nodes_checked = 0;
        if !self.free_nodes_join(&ctx, checker, cache, &mut nodes_checked)? {
            let mut s = std::mem::take(&mut cache.vertices);
            let e = ctx.no_path_with(&mut s, cache, 0, 0);
            cache.vertices = s;
            return Err(e);
        }
        let mut lpa = Lpa::new(&ctx, std::mem::take(&mut cache.vertices));
        lpa.nodes_checked = nodes_checked;
        lpa.push(&ctx, ctx.start)?;
        let (mut checked, mut invalidated, mut searches, mut restarts) = (0, 0, 0, 0);
        let mut changed: Vec<usize> = Vec::new();
        // The heap entries of the last search from scratch, and the budget
        // of a repair.
        let mut fresh_work = None;
        loop {
            searches += 1;
            let budget = fresh_work.map_or(usize::MAX, |w: usize| {
                w.max(REPAIR_MIN_WORK).saturating_mul(self.repair_factor)
            });
            let mut solved = lpa.solve(&ctx, cache, checker, budget)?;
            if let Solved::OverBudget = solved {
                // Start again from what is known of the scene now: the
                // same answer as the repair's, for less.
                searches += 1;
                restarts += 1;
                let nodes_checked = lpa.nodes_checked;
                lpa = Lpa::new(&ctx, std::mem::take(&mut lpa.s));
                lpa.nodes_checked = nodes_checked;
                lpa.push(&ctx, ctx.start)?;
                solved = lpa.solve(&ctx, cache, checker, usize::MAX)?;
                fresh_work = None;
            }
            if fresh_work.is_none() {
                fresh_work = Some(lpa.work);
            }
            let (vertices, edges, cost) = match solved {
                Solved::Found(found) => found,
                Solved::NoPath | Solved::OverBudget => {
                    let e = ctx.no_path_with(&mut lpa.s, cache, checked, invalidated);
                    cache.vertices = lpa.s;
                    return Err(e);
                }
            };
            changed.clear();
            let (n_checked, n_invalid) =
                ctx.check_path(cache, checker, &vertices, &edges, &mut changed)?;
            checked += n_checked;
            invalidated += n_invalid;
            let all_valid = n_invalid == 0;
            for &v in &changed {
                lpa.update(&ctx, cache, v)?;
            }
            if all_valid {
                let nodes_checked = lpa.nodes_checked;
                tracing::debug!(
                    searches,
                    restarts,
                    checked,
                    nodes_checked,
                    invalidated,
                    cost,
                    "lazy query done"
                );
                cache.vertices = lpa.s;
                let (steps, states) = Self::finish(&ctx, &vertices);
                return Ok(PathResult {
                    steps,
                    states,
                    cost,
                    edges_checked: checked,
                    nodes_checked,
                    edges_invalidated: invalidated,
                    searches,
                    restarts,
                });
            }
        }
    }

    /// The eager baseline: check every edge (of the roadmap and of the
    /// start/goal connections), then one Dijkstra search.
    ///
    /// # Errors
    /// As [`Roadmap::query`].
    pub fn query_eager<C: EdgeChecker<S>>(
        &self,
        start: &Endpoint<S>,
        goal: &Endpoint<S>,
        metric: &dyn Metric<S>,
        checker: &C,
        cache: &mut EdgeCache,
    ) -> Result<PathResult<S>, PrmError> {
        self.check_cache(cache)?;
        let mut ctx = self.context(start, goal, metric, false)?;
        self.endpoints_free(&ctx, checker)?;
        let (mut checked, mut invalidated) = (0, 0);
        let rows = ctx.rows;
        let mut keys: Vec<(usize, usize, EdgeKey)> = (0..ctx.n())
            .flat_map(|u| {
                rows.out(u)
                    .iter()
                    .map(move |a| (u, a.node as usize, EdgeKey::Real(a.edge as usize)))
            })
            .collect();
        keys.extend(
            ctx.start_out
                .iter()
                .map(|&(v, _)| (ctx.start_vertex(), v, EdgeKey::FromStart(v))),
        );
        keys.extend(
            ctx.goal_in
                .keys()
                .map(|&u| (u, ctx.goal_vertex(), EdgeKey::ToGoal(u))),
        );
        for (a, b, key) in keys {
            if ctx.status(cache, key) != UNKNOWN {
                continue;
            }
            checked += 1;
            let free = checker
                .edge_free(ctx.state(a), ctx.state(b))
                .map_err(|e| PrmError::Checker(Box::new(e)))?;
            invalidated += usize::from(!free);
            ctx.set_status(cache, key, (a, b), if free { VALID } else { INVALID });
        }
        match ctx.search(&mut Vertices::default(), cache, true)? {
            Some((vertices, _, cost)) => {
                let (steps, states) = Self::finish(&ctx, &vertices);
                Ok(PathResult {
                    steps,
                    states,
                    cost,
                    edges_checked: checked,
                    nodes_checked: 0,
                    edges_invalidated: invalidated,
                    searches: 1,
                    restarts: 0,
                })
            }
            None => Err(ctx.no_path(cache, checked, invalidated)),
        }
    }
}

/// A scene without obstacles: every state and edge is free
/// ([`Roadmap::warm_up`]).
struct NoObstacles;

impl<S> EdgeChecker<S> for NoObstacles {
    type Error = std::convert::Infallible;

    fn state_free(&self, _: &S) -> Result<bool, Self::Error> {
        Ok(true)
    }

    fn edge_free(&self, _: &S, _: &S) -> Result<bool, Self::Error> {
        Ok(true)
    }
}
