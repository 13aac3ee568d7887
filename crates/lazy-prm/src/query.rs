//! The lazy query: A* over unchecked edges, checking only the path found,
//! dropping what collides and searching again.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use kspace_types::{AsImageState, EdgeChecker, Metric, select_k_smallest};

use crate::landmarks::GoalBounds;
use crate::roadmap::{Adjacency, SearchView};
use crate::{NoPathReason, PrmError, Roadmap};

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

const UNKNOWN: u8 = 0;
const VALID: u8 = 1;
const INVALID: u8 = 2;

/// What is known about each roadmap edge in one scene. Reuse it for every
/// query in that scene; for a new scene, [`EdgeCache::clear`] it (or make
/// a new one, [`Roadmap::edge_cache`]).
#[derive(Debug, Clone)]
pub struct EdgeCache {
    /// By the edge's slot in the search rows.
    status: Vec<u8>,
    nodes: Vec<u8>,
    /// The edge slots and nodes given a verdict since the last clear, so
    /// that clearing costs what was checked, not the roadmap's size;
    /// `None` before the first clear (a cache used for one scene keeps no
    /// list) and once there were too many to be worth keeping.
    touched: Option<(Vec<u32>, Vec<u32>)>,
    /// The search's per-vertex buffers, kept between queries.
    vertices: Vertices,
    /// The reachability check's marks, kept between queries.
    marks: Marks,
}

impl EdgeCache {
    /// Forgets every verdict, for a new scene, and keeps the buffers: a
    /// query after it checks everything afresh, as with a new cache,
    /// without the new cache's allocation and zeroing (about 20 MB at
    /// 295,000 nodes, several percent of a query there). Costs what the
    /// queries since the last clear checked (the first clear of a cache
    /// fills its statuses once).
    pub fn clear(&mut self) {
        match &mut self.touched {
            Some((edges, nodes)) => {
                for &e in edges.iter() {
                    self.status[e as usize] = UNKNOWN;
                }
                for &v in nodes.iter() {
                    self.nodes[v as usize] = UNKNOWN;
                }
                edges.clear();
                nodes.clear();
            }
            None => {
                self.status.fill(UNKNOWN);
                self.nodes.fill(UNKNOWN);
                self.touched = Some((Vec::new(), Vec::new()));
            }
        }
    }

    /// Records a verdict on the edge in search-row slot `e`.
    fn set_edge(&mut self, e: usize, status: u8) {
        if self.status[e] == UNKNOWN {
            self.touch(e, true);
        }
        self.status[e] = status;
    }

    /// Records a verdict on node `v` (search position).
    fn set_node(&mut self, v: usize, status: u8) {
        if self.nodes[v] == UNKNOWN {
            self.touch(v, false);
        }
        self.nodes[v] = status;
    }

    fn touch(&mut self, i: usize, edge: bool) {
        let Some((edges, nodes)) = &mut self.touched else {
            return;
        };
        // Past a sixteenth of the edges, clearing by filling is cheap
        // beside the checks that were made.
        if edges.len() + nodes.len() > self.status.len() / 16 {
            self.touched = None;
            return;
        }
        // Slots and nodes are below `u32::MAX` (the rows' own indices).
        if edge {
            edges.push(i as u32);
        } else {
            nodes.push(i as u32);
        }
    }

    /// Edges known to be free.
    pub fn n_valid(&self) -> usize {
        self.status.iter().filter(|&&s| s == VALID).count()
    }

    /// Edges known to collide.
    pub fn n_invalid(&self) -> usize {
        self.status.iter().filter(|&&s| s == INVALID).count()
    }

    /// Nodes known to collide (their edges are unusable too).
    pub fn n_invalid_nodes(&self) -> usize {
        self.nodes.iter().filter(|&&s| s == INVALID).count()
    }

    /// Whether node `v`, at `state`, is free: asked of `checker` once a
    /// scene, and counted in `checks` when it is.
    fn node_free<S, C: EdgeChecker<S>>(
        &mut self,
        v: usize,
        state: &S,
        checker: &C,
        checks: &mut usize,
    ) -> Result<bool, PrmError> {
        if self.nodes[v] == UNKNOWN {
            *checks += 1;
            let free = checker
                .state_free(state)
                .map_err(|e| PrmError::Checker(Box::new(e)))?;
            self.set_node(v, if free { VALID } else { INVALID });
        }
        Ok(self.nodes[v] == VALID)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum EdgeKey {
    /// A roadmap edge, by its slot in the search rows
    /// ([`crate::roadmap::Arc::edge`]).
    Real(usize),
    FromStart(usize),
    ToGoal(usize),
}

/// A path found: its vertices, its edges and its cost.
type Found = (Vec<usize>, Vec<EdgeKey>, f64);

#[derive(Debug, Clone, Copy)]
struct HeapEntry {
    f: f64,
    g: f64,
    vertex: usize,
}

impl PartialEq for HeapEntry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for HeapEntry {}
impl PartialOrd for HeapEntry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for HeapEntry {
    /// Reversed, so the max-heap pops the smallest f, then smallest vertex.
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .f
            .total_cmp(&self.f)
            .then(other.vertex.cmp(&self.vertex))
    }
}

/// Per-query search context: the virtual start/goal vertices and their edges.
///
/// Every vertex here is a search position ([`Adjacency`]), `n` and `n + 1`
/// the start and goal states; node ids cross in and out at
/// [`Roadmap::context`], [`Roadmap::finish`] and in errors.
struct Ctx<'a, S> {
    rm: &'a Roadmap<S>,
    rows: &'a Adjacency,
    view: &'a SearchView<S>,
    start: usize,
    goal: usize,
    start_state: &'a S,
    goal_state: &'a S,
    start_out: Vec<(usize, f64)>,
    goal_in: HashMap<usize, f64>,
    virtual_status: HashMap<EdgeKey, u8>,
    /// The metric, when it is a true metric whose distance to the goal
    /// bounds the path length.
    metric_bound: Option<&'a dyn Metric<S>>,
    /// The goal's landmark values, when the roadmap has landmarks.
    goal_bounds: Option<GoalBounds>,
}

impl<'a, S> Ctx<'a, S> {
    fn n(&self) -> usize {
        self.rm.nodes.len()
    }

    fn start_vertex(&self) -> usize {
        self.n()
    }

    fn goal_vertex(&self) -> usize {
        self.n() + 1
    }

    fn state(&self, v: usize) -> &S {
        if v == self.start_vertex() {
            self.start_state
        } else if v == self.goal_vertex() {
            self.goal_state
        } else {
            &self.view.states[v]
        }
    }

    /// The node id of vertex `v` (the start and goal states keep theirs).
    fn id(&self, v: usize) -> usize {
        if v < self.n() { self.rows.id(v) } else { v }
    }

    /// Whether the start and the goal are one vertex or joined by an edge
    /// of their own (from a start state straight to a goal state).
    fn ends_joined(&self) -> bool {
        self.start == self.goal || self.start_out.iter().any(|&(v, _)| v == self.goal)
    }

    /// The roadmap nodes a path leaves the start by: its node, or its
    /// state's neighbours.
    fn start_nodes(&self) -> Vec<usize> {
        if self.start < self.n() {
            vec![self.start]
        } else {
            self.start_out.iter().map(|&(v, _)| v).collect()
        }
    }

    /// The roadmap nodes a path reaches the goal by: its node, or its
    /// state's neighbours, in search order.
    fn goal_nodes(&self) -> Vec<usize> {
        if self.goal < self.n() {
            vec![self.goal]
        } else {
            let mut nodes: Vec<usize> = self.goal_in.keys().copied().collect();
            nodes.sort_unstable();
            nodes
        }
    }

    fn status(&self, cache: &EdgeCache, key: EdgeKey) -> u8 {
        match key {
            EdgeKey::Real(e) => cache.status[e],
            other => self.virtual_status.get(&other).copied().unwrap_or(UNKNOWN),
        }
    }

    /// Records the verdict on edge `key` from `a` to `b`.
    fn set_status(
        &mut self,
        cache: &mut EdgeCache,
        key: EdgeKey,
        (a, b): (usize, usize),
        status: u8,
    ) {
        match key {
            EdgeKey::Real(e) => {
                cache.set_edge(e, status);
                // The check is symmetric, so the reverse edge `b -> a`
                // shares the verdict: it is among the in-edges of `a`,
                // one short contiguous row (a table of every edge's
                // reverse took 0.8 s to build at 295,000 nodes, more than
                // all the queries' lookups).
                if let Some(r) = self.rows.edge(b, a) {
                    cache.set_edge(r, status);
                }
            }
            other => {
                self.virtual_status.insert(other, status);
            }
        }
    }

    fn for_each_out(&self, u: usize, mut f: impl FnMut(usize, f64, EdgeKey)) {
        if u == self.start_vertex() {
            for &(v, w) in &self.start_out {
                f(v, w, EdgeKey::FromStart(v));
            }
            return;
        }
        if u >= self.n() {
            return;
        }
        for a in self.rows.out(u) {
            f(a.node as usize, a.weight, EdgeKey::Real(a.edge as usize));
        }
        if let Some(&w) = self.goal_in.get(&u) {
            f(self.goal_vertex(), w, EdgeKey::ToGoal(u));
        }
    }

    /// The error when no valid path remains: disconnected when none exists
    /// even ignoring collisions, else blocked.
    fn no_path(
        &self,
        cache: &EdgeCache,
        edges_checked: usize,
        edges_invalidated: usize,
    ) -> PrmError {
        self.no_path_with(
            &mut Vertices::default(),
            cache,
            edges_checked,
            edges_invalidated,
        )
    }

    /// [`Ctx::no_path`] searching in `s` (its values are reset first).
    fn no_path_with(
        &self,
        s: &mut Vertices,
        cache: &EdgeCache,
        edges_checked: usize,
        edges_invalidated: usize,
    ) -> PrmError {
        let known = if self.ends_joined() {
            Some(true)
        } else {
            self.rm
                .components()
                .reach(self.start_nodes(), self.goal_nodes())
        };
        let reason = match known
            .map(Ok)
            .unwrap_or_else(|| self.search(s, cache, false).map(|found| found.is_some()))
        {
            Err(e) => return e,
            Ok(false) => NoPathReason::Disconnected,
            Ok(true) => NoPathReason::Blocked,
        };
        PrmError::NoPath {
            reason,
            edges_checked,
            edges_invalidated,
        }
    }

    /// The heuristic of vertex `v`: the largest of the landmark bound and
    /// the metric's distance to the goal (a true metric only); `+inf`
    /// when `v` cannot reach the goal.
    /// Cached in `s` until its next reset (the goal is fixed for a query).
    fn heuristic(&self, s: &mut Vertices, v: usize) -> Result<f64, PrmError> {
        let cached = s.h(v);
        if !cached.is_nan() {
            return Ok(cached);
        }
        let h = self.bound(v)?;
        s.set_h(v, h);
        Ok(h)
    }

    /// [`Ctx::heuristic`] uncached.
    fn bound(&self, v: usize) -> Result<f64, PrmError> {
        let mut h = 0.0f64;
        if v != self.goal && v < self.n() {
            if let (Some(lm), Some(gb)) = (&self.view.landmarks, &self.goal_bounds) {
                h = lm.bound(gb, v);
            }
            if let Some(metric) = self.metric_bound.filter(|_| h.is_finite()) {
                let d = metric.distance(&self.view.states[v], self.goal_state)?;
                if !(d.is_finite() && d >= 0.0) {
                    return Err(PrmError::BadDistance {
                        metric: metric.name().to_owned(),
                        value: d,
                        from: self.id(v),
                        to: self.id(self.goal),
                    });
                }
                h = h.max(d);
            }
        }
        Ok(h)
    }

    /// A* from `start` to `goal`, skipping edges and nodes known invalid
    /// when `respect_invalid`; `s` is reset first. Returns the vertices,
    /// the edges and the cost.
    fn search(
        &self,
        s: &mut Vertices,
        cache: &EdgeCache,
        respect_invalid: bool,
    ) -> Result<Option<Found>, PrmError> {
        s.reset(self.n() + 2);
        s.set_g(self.start, 0.0);
        let h0 = self.heuristic(s, self.start)?;
        if h0.is_infinite() {
            return Ok(None);
        }
        let mut heap = BinaryHeap::new();
        heap.push(HeapEntry {
            f: h0,
            g: 0.0,
            vertex: self.start,
        });
        let n = self.n();
        let mut out = Vec::new();
        while let Some(HeapEntry { g, vertex: u, .. }) = heap.pop() {
            if g > s.g(u) {
                continue;
            }
            if u == self.goal {
                let mut vertices = vec![u];
                let mut edges = Vec::new();
                let mut cur = u;
                while let Some((p, key)) = s.back(cur) {
                    vertices.push(p);
                    edges.push(key);
                    cur = p;
                }
                vertices.reverse();
                edges.reverse();
                return Ok(Some((vertices, edges, g)));
            }
            out.clear();
            self.for_each_out(u, |v, w, key| out.push((v, w, key)));
            for &(v, w, key) in &out {
                if respect_invalid
                    && (self.status(cache, key) == INVALID || (v < n && cache.nodes[v] == INVALID))
                {
                    continue;
                }
                let cand = g + w;
                if cand < s.g(v) {
                    let h = self.heuristic(s, v)?;
                    if h.is_infinite() {
                        continue;
                    }
                    s.set_g(v, cand);
                    s.set_back(v, Some((u, key)));
                    heap.push(HeapEntry {
                        f: cand + h,
                        g: cand,
                        vertex: v,
                    });
                }
            }
        }
        Ok(None)
    }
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
            // Every node on the path was checked when the search expanded
            // it. Check every unchecked edge of the path (not only up to
            // the first collision): checks cost microseconds, searches
            // more, so fewer searches win. Extra checks never change the
            // answer: the path returned is still the shortest whose every
            // part was checked.
            let mut all_valid = true;
            changed.clear();
            for (i, &key) in edges.iter().enumerate() {
                let (a, b) = (vertices[i], vertices[i + 1]);
                let node_bad = |v: usize| v < n && cache.nodes[v] == INVALID;
                if ctx.status(cache, key) == VALID || node_bad(a) || node_bad(b) {
                    continue;
                }
                checked += 1;
                let free = checker
                    .edge_free(ctx.state(a), ctx.state(b))
                    .map_err(|e| PrmError::Checker(Box::new(e)))?;
                ctx.set_status(cache, key, (a, b), if free { VALID } else { INVALID });
                if !free {
                    invalidated += 1;
                    all_valid = false;
                    changed.push(b);
                    if matches!(key, EdgeKey::Real(_)) {
                        // The reverse edge shares the verdict.
                        changed.push(a);
                    }
                }
            }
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

/// How far past the goal's key the search goes before it stops, relative:
/// far more than the landmark bounds' slack and rounding, far less than
/// any real difference of path lengths.
const KEY_TOLERANCE: f64 = 1e-7;

/// An LPA* entry: key `(k1, k2)`, then the vertex, smallest first. The
/// keys are kept as [`ordered`] bits, so that the heap compares integers
/// (in the order of `f64::total_cmp`: the comparisons were a tenth of a
/// learned query at 295,247 nodes).
#[derive(Debug, Clone, Copy)]
struct LpaEntry {
    k1: u64,
    k2: u64,
    vertex: usize,
}

/// `x`'s bits, mapped so that unsigned order is `f64::total_cmp`'s.
fn ordered(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

/// The inverse of [`ordered`].
fn unordered(u: u64) -> f64 {
    f64::from_bits(if u >> 63 == 1 { u & !(1 << 63) } else { !u })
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

impl LpaEntry {
    /// Whether this entry comes off the heap before `other`: the smaller
    /// key, then the smaller vertex.
    #[inline]
    fn before(&self, other: &Self) -> bool {
        (self.k1, self.k2, self.vertex) < (other.k1, other.k2, other.vertex)
    }
}

/// LPA*'s queue: a binary heap with one entry a vertex, which moves when
/// the vertex's key changes and leaves when the vertex is consistent (a
/// heap of every key ever pushed held three to five stale entries for
/// each live one, each popped at a heap's cost). Kept in [`Vertices`];
/// cleared by removing what is left in it.
#[derive(Debug, Clone, Default)]
struct LpaHeap {
    entries: Vec<LpaEntry>,
    /// Each vertex's index in `entries`, plus one (0: not queued).
    place: Vec<u32>,
}

impl LpaHeap {
    /// Empties it, for `n` vertices.
    fn reset(&mut self, n: usize) {
        if self.place.len() == n {
            for e in &self.entries {
                self.place[e.vertex] = 0;
            }
        } else {
            self.place = vec![0; n];
        }
        self.entries.clear();
    }

    fn peek(&self) -> Option<LpaEntry> {
        self.entries.first().copied()
    }

    /// Queues `e.vertex` with `e`'s key, or moves it there when queued.
    fn set(&mut self, e: LpaEntry) {
        match self.place[e.vertex] {
            0 => {
                self.entries.push(e);
                self.up(self.entries.len() - 1);
            }
            at => {
                let i = at as usize - 1;
                let old = std::mem::replace(&mut self.entries[i], e);
                if e.before(&old) {
                    self.up(i);
                } else {
                    self.down(i);
                }
            }
        }
    }

    /// Takes `v` off the queue, when there.
    fn remove(&mut self, v: usize) {
        let at = std::mem::replace(&mut self.place[v], 0);
        if at == 0 {
            return;
        }
        let i = at as usize - 1;
        let Some(last) = self.entries.pop() else {
            return;
        };
        if i < self.entries.len() {
            self.put(i, last);
            if i > 0 && last.before(&self.entries[(i - 1) / 2]) {
                self.up(i);
            } else {
                self.down(i);
            }
        }
    }

    /// Takes the first entry off.
    fn pop(&mut self) -> Option<LpaEntry> {
        let first = self.peek()?;
        self.remove(first.vertex);
        Some(first)
    }

    /// Puts `e` at index `i`, and records that it is there.
    fn put(&mut self, i: usize, e: LpaEntry) {
        self.entries[i] = e;
        self.place[e.vertex] = i as u32 + 1;
    }

    fn up(&mut self, mut i: usize) {
        let e = self.entries[i];
        while i > 0 {
            let parent = (i - 1) / 2;
            if !e.before(&self.entries[parent]) {
                break;
            }
            self.put(i, self.entries[parent]);
            i = parent;
        }
        self.put(i, e);
    }

    fn down(&mut self, mut i: usize) {
        let e = self.entries[i];
        let len = self.entries.len();
        loop {
            let left = 2 * i + 1;
            if left >= len {
                break;
            }
            let right = left + 1;
            let child = if right < len && self.entries[right].before(&self.entries[left]) {
                right
            } else {
                left
            };
            if !self.entries[child].before(&e) {
                break;
            }
            self.put(i, self.entries[child]);
            i = child;
        }
        self.put(i, e);
    }
}

/// Lifelong Planning A* (Koenig, Likhachev and Furcy, 2004) over one
/// query's roadmap: the lazy query's repeated searches, each reusing the
/// last one's work. Edges are only ever removed (found in collision), and
/// only the vertices whose distance that changes are searched again.
struct Lpa {
    s: Vertices,
    /// Weights of the start's edges by target, for in-edge scans.
    start_in: HashMap<usize, f64>,
    /// The goal's in-edges, in search order (the map's order is not fixed).
    goal_in: Vec<(usize, f64)>,
    scratch: Vec<(usize, f64, EdgeKey)>,
    /// Node checks made at first expansion.
    nodes_checked: usize,
    /// Entries taken off the heap by the last [`Lpa::solve`].
    work: usize,
}

/// What [`Lpa::solve`] came to.
enum Solved {
    Found(Found),
    NoPath,
    OverBudget,
}

/// [`Roadmap::set_repair_factor`]'s default. After an edge near the start
/// fails, LPA* re-derives most of what the search had reached, vertex by
/// vertex: on a 295,247-node learned roadmap, repairs of 110,000 and
/// 151,000 entries (and five times as many stale ones, before the queue
/// kept one entry a vertex) where the search from scratch had taken
/// 27,000. On that roadmap's 100 queries (means, ms): factor 0 8.6, 1
/// 8.9-9.2, 2 9.4-9.5, 4 10.2-10.3, every repair kept 10.5; the image
/// roadmap 4.8-4.9, 5.0, 5.1 and 4.9-5.0 (factors 0, 1, 2, all kept). At
/// the study's 2,954 nodes no repair reaches the least budget, and every
/// search from scratch (factor 0) is 30 % slower in the obstacle scenes.
pub(crate) const DEFAULT_REPAIR_FACTOR: usize = 1;

/// The least budget of a repair, in heap entries, before the factor:
/// small searches repair as they like.
const REPAIR_MIN_WORK: usize = 4_096;

impl Lpa {
    fn new<S>(ctx: &Ctx<'_, S>, mut s: Vertices) -> Self {
        s.reset(ctx.n() + 2);
        let mut goal_in: Vec<(usize, f64)> = ctx.goal_in.iter().map(|(&u, &w)| (u, w)).collect();
        goal_in.sort_by_key(|&(u, _)| u);
        let mut lpa = Self {
            s,
            start_in: ctx.start_out.iter().copied().collect(),
            goal_in,
            scratch: Vec::new(),
            nodes_checked: 0,
            work: 0,
        };
        lpa.s.set_rhs(ctx.start, 0.0);
        lpa
    }

    /// Whether the edge `a -> b` may be used.
    fn usable<S>(ctx: &Ctx<'_, S>, cache: &EdgeCache, a: usize, b: usize, key: EdgeKey) -> bool {
        let n = ctx.n();
        ctx.status(cache, key) != INVALID
            && !(a < n && cache.nodes[a] == INVALID)
            && !(b < n && cache.nodes[b] == INVALID)
    }

    /// Queues `v` when it is inconsistent (and can reach the goal), with
    /// its current key; takes it off the queue otherwise.
    fn push<S>(&mut self, ctx: &Ctx<'_, S>, v: usize) -> Result<(), PrmError> {
        if self.s.g(v) == self.s.rhs(v) {
            self.s.heap.remove(v);
            return Ok(());
        }
        let h = ctx.heuristic(&mut self.s, v)?;
        if h.is_infinite() {
            self.s.heap.remove(v);
            return Ok(());
        }
        let k2 = self.s.g(v).min(self.s.rhs(v));
        self.s.heap.set(LpaEntry {
            k1: ordered(k2 + h),
            k2: ordered(k2),
            vertex: v,
        });
        Ok(())
    }

    /// The current key of `v`, when queued.
    fn key<S>(&mut self, ctx: &Ctx<'_, S>, v: usize) -> Result<(f64, f64), PrmError> {
        let k2 = self.s.g(v).min(self.s.rhs(v));
        Ok((k2 + ctx.heuristic(&mut self.s, v)?, k2))
    }

    /// Recomputes `rhs(v)` from its usable in-edges, then queues it.
    fn update<S>(&mut self, ctx: &Ctx<'_, S>, cache: &EdgeCache, v: usize) -> Result<(), PrmError> {
        if v != ctx.start {
            let (mut best, mut back) = (f64::INFINITY, None);
            let mut consider = |p: usize, w: f64, key: EdgeKey, s: &Vertices| {
                let c = s.g(p) + w;
                if c < best && Self::usable(ctx, cache, p, v, key) {
                    best = c;
                    back = Some((p, key));
                }
            };
            if v == ctx.goal_vertex() {
                for &(u, w) in &self.goal_in {
                    consider(u, w, EdgeKey::ToGoal(u), &self.s);
                }
            } else if v < ctx.n() {
                for a in ctx.rows.inc(v) {
                    consider(
                        a.node as usize,
                        a.weight,
                        EdgeKey::Real(a.edge as usize),
                        &self.s,
                    );
                }
            }
            if ctx.start == ctx.start_vertex()
                && let Some(&w) = self.start_in.get(&v)
            {
                consider(ctx.start, w, EdgeKey::FromStart(v), &self.s);
            }
            self.s.set_rhs(v, best);
            self.s.set_back(v, back);
        }
        self.push(ctx, v)
    }

    /// Brings the goal's distance up to date, within `budget` entries
    /// taken off the heap. Returns the path's vertices, edges and cost,
    /// `NoPath` when the goal is unreachable, `OverBudget` when the
    /// budget ran out first (the values are then half repaired: start
    /// again with a fresh [`Lpa`]).
    ///
    /// A node is collision-checked when it is first expanded: one that
    /// collides is dropped there, before any vertex gets its distance
    /// through it, so the search never walks into a colliding region and
    /// only that region's rim is ever checked.
    fn solve<S, C: EdgeChecker<S>>(
        &mut self,
        ctx: &Ctx<'_, S>,
        cache: &mut EdgeCache,
        checker: &C,
        budget: usize,
    ) -> Result<Solved, PrmError> {
        let goal = ctx.goal;
        let n = ctx.n();
        self.work = 0;
        loop {
            if self.work >= budget {
                return Ok(Solved::OverBudget);
            }
            // The queue holds each inconsistent vertex once, at its current
            // key ([`Lpa::push`] follows every change of `g` or `rhs`).
            let Some(top) = self.s.heap.peek() else { break };
            debug_assert!(
                self.s.g(top.vertex) != self.s.rhs(top.vertex)
                    && self
                        .key(ctx, top.vertex)
                        .is_ok_and(|(k1, k2)| (ordered(k1), ordered(k2)) == (top.k1, top.k2)),
                "a stale queue entry for vertex {}",
                top.vertex
            );
            let goal_key = self.key(ctx, goal)?;
            // Clearly past the goal's key: with zero-weight edges (equal
            // states) a vertex on the goal's path can tie with it, and the
            // bounds' rounding and slack can put it a hair above.
            let past = unordered(top.k1) > goal_key.0 + KEY_TOLERANCE * (1.0 + goal_key.0.abs());
            if past && self.s.g(goal) == self.s.rhs(goal) {
                break;
            }
            self.work += 1;
            self.s.heap.pop();
            let u = top.vertex;
            // A node is checked when first expanded (an expanded node was
            // checked): g(u) is still infinite then, so no vertex's rhs
            // came through u, and a colliding u just leaves.
            if u < n
                && !cache.node_free(u, &ctx.view.states[u], checker, &mut self.nodes_checked)?
            {
                self.s.set_rhs(u, f64::INFINITY);
                self.s.set_back(u, None);
                continue;
            }
            let mut out = std::mem::take(&mut self.scratch);
            out.clear();
            ctx.for_each_out(u, |v, w, key| out.push((v, w, key)));
            if self.s.g(u) > self.s.rhs(u) {
                let gu = self.s.rhs(u);
                self.s.set_g(u, gu);
                for &(v, w, key) in &out {
                    if v != ctx.start
                        && gu + w < self.s.rhs(v)
                        && Self::usable(ctx, cache, u, v, key)
                    {
                        self.s.set_rhs(v, gu + w);
                        self.s.set_back(v, Some((u, key)));
                        self.push(ctx, v)?;
                    }
                }
            } else {
                self.s.set_g(u, f64::INFINITY);
                self.update_through(ctx, cache, u, &out)?;
            }
            self.scratch = out;
        }
        if !self.s.g(goal).is_finite() {
            return Ok(Solved::NoPath);
        }
        // Follow the back pointers; a cycle (possible only through
        // zero-weight edges) falls back to a fresh A* search.
        let (mut vertices, mut edges) = (vec![goal], Vec::new());
        let mut v = goal;
        while v != ctx.start {
            match self.s.back(v) {
                Some((p, key)) if vertices.len() <= ctx.n() + 2 => {
                    edges.push(key);
                    vertices.push(p);
                    v = p;
                }
                _ => {
                    return Ok(ctx
                        .search(&mut Vertices::default(), cache, true)?
                        .map_or(Solved::NoPath, Solved::Found));
                }
            }
        }
        vertices.reverse();
        edges.reverse();
        Ok(Solved::Found((vertices, edges, self.s.g(goal))))
    }

    /// Updates the successors (`out`, `u`'s out-edges) whose `rhs` came
    /// through `u`, then `u` itself: after `u`'s distance rose or `u`
    /// became unusable.
    fn update_through<S>(
        &mut self,
        ctx: &Ctx<'_, S>,
        cache: &EdgeCache,
        u: usize,
        out: &[(usize, f64, EdgeKey)],
    ) -> Result<(), PrmError> {
        for &(v, _, _) in out {
            if self.s.back(v).is_some_and(|(p, _)| p == u) {
                self.update(ctx, cache, v)?;
            }
        }
        self.update(ctx, cache, u)
    }
}

/// LPA*'s per-vertex values, reset in O(1) between queries by a
/// generation stamp, so a query costs what it touches, not the roadmap's
/// size. Kept in the [`EdgeCache`] between queries.
///
/// A vertex's values lie together (one cache line where five arrays
/// took five), as raw words: `g`, `rhs` and `h` as f64 bits, then the
/// back pointer (the predecessor that gives `rhs` plus one, 0: none, in
/// the high 32 bits, and the roadmap edge from it in the low 32; an edge
/// from the start state or to the goal state is told by its ends), then
/// the stamp. Allocated zeroed (a stamp of 0 is never current), so a
/// fresh cache's buffers cost only the pages a query touches.
#[derive(Debug, Clone, Default)]
pub(crate) struct Vertices {
    slots: Vec<[u64; 5]>,
    generation: u64,
    /// LPA*'s queue ([`Lpa`]).
    heap: LpaHeap,
}

const G: usize = 0;
const RHS: usize = 1;
const H: usize = 2;
const BACK: usize = 3;
const STAMP: usize = 4;

impl Vertices {
    /// Forgets every value; sized for `n` vertices (the roadmap's nodes,
    /// then the start and the goal state).
    fn reset(&mut self, n: usize) {
        if self.slots.len() != n {
            self.slots = vec![[0; 5]; n];
            self.generation = 0;
        }
        self.generation += 1;
        self.heap.reset(n);
    }

    fn fresh(&self, v: usize) -> bool {
        self.slots[v][STAMP] == self.generation
    }

    fn touch(&mut self, v: usize) {
        let generation = self.generation;
        let slot = &mut self.slots[v];
        if slot[STAMP] != generation {
            *slot = [
                f64::INFINITY.to_bits(),
                f64::INFINITY.to_bits(),
                f64::NAN.to_bits(),
                0,
                generation,
            ];
        }
    }

    fn value(&self, v: usize, field: usize, unset: f64) -> f64 {
        let slot = &self.slots[v];
        if slot[STAMP] == self.generation {
            f64::from_bits(slot[field])
        } else {
            unset
        }
    }

    fn g(&self, v: usize) -> f64 {
        self.value(v, G, f64::INFINITY)
    }

    fn rhs(&self, v: usize) -> f64 {
        self.value(v, RHS, f64::INFINITY)
    }

    fn back(&self, v: usize) -> Option<(usize, EdgeKey)> {
        let packed = if self.fresh(v) {
            self.slots[v][BACK]
        } else {
            0
        };
        let pred = (packed >> 32) as usize;
        if pred == 0 {
            return None;
        }
        let (p, n) = (pred - 1, self.slots.len() - 2);
        let key = if p == n {
            EdgeKey::FromStart(v)
        } else if v == n + 1 {
            EdgeKey::ToGoal(p)
        } else {
            EdgeKey::Real((packed & 0xffff_ffff) as usize)
        };
        Some((p, key))
    }

    fn h(&self, v: usize) -> f64 {
        self.value(v, H, f64::NAN)
    }

    fn set_g(&mut self, v: usize, x: f64) {
        self.touch(v);
        self.slots[v][G] = x.to_bits();
    }

    fn set_rhs(&mut self, v: usize, x: f64) {
        self.touch(v);
        self.slots[v][RHS] = x.to_bits();
    }

    fn set_back(&mut self, v: usize, x: Option<(usize, EdgeKey)>) {
        self.touch(v);
        self.slots[v][BACK] = match x {
            None => 0,
            Some((p, key)) => {
                let edge = match key {
                    EdgeKey::Real(e) => e as u64,
                    EdgeKey::FromStart(_) | EdgeKey::ToGoal(_) => 0,
                };
                ((p as u64 + 1) << 32) | edge
            }
        };
    }

    fn set_h(&mut self, v: usize, x: f64) {
        self.touch(v);
        self.slots[v][H] = x.to_bits();
    }
}

/// Which end's search reached each node, by generation stamp (two values
/// a query), so a query costs what it touches, not the roadmap's size.
#[derive(Debug, Clone, Default)]
pub(crate) struct Marks {
    mark: Vec<u32>,
    generation: u32,
}

impl Marks {
    /// Forgets every mark; sized for `n` nodes. Returns the start's and
    /// the goal's mark.
    fn reset(&mut self, n: usize) -> (u32, u32) {
        if self.mark.len() != n {
            *self = Self {
                mark: vec![0; n],
                generation: 0,
            };
        }
        if self.generation >= u32::MAX - 2 {
            self.mark.fill(0);
            self.generation = 0;
        }
        self.generation += 2;
        (self.generation - 1, self.generation)
    }

    fn get(&self, v: usize) -> u32 {
        self.mark[v]
    }

    fn set(&mut self, v: usize, m: u32) {
        self.mark[v] = m;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The queue against a list of each vertex's entry: random keys set,
    /// moved both ways, removed and popped, and reset with entries left.
    #[test]
    fn the_queue_pops_the_least_entry_and_moves_keys() {
        let n = 64;
        let mut heap = LpaHeap::default();
        heap.reset(n);
        let mut want: Vec<Option<LpaEntry>> = vec![None; n];
        let mut x = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for round in 0..20_000 {
            let v = (next() % n as u64) as usize;
            match next() % 5 {
                0 | 1 => {
                    // Few distinct keys, so that ties go by vertex.
                    let e = LpaEntry {
                        k1: next() % 8,
                        k2: next() % 3,
                        vertex: v,
                    };
                    heap.set(e);
                    want[v] = Some(e);
                }
                2 => {
                    heap.remove(v);
                    want[v] = None;
                }
                3 => {
                    let least = want
                        .iter()
                        .flatten()
                        .copied()
                        .reduce(|a, b| if b.before(&a) { b } else { a });
                    let got = heap.pop();
                    assert_eq!(
                        got.map(|e| (e.k1, e.k2, e.vertex)),
                        least.map(|e| (e.k1, e.k2, e.vertex)),
                        "round {round}"
                    );
                    if let Some(e) = least {
                        want[e.vertex] = None;
                    }
                }
                _ if round % 1_000 == 0 => {
                    heap.reset(n);
                    want.fill(None);
                }
                _ => {}
            }
            assert_eq!(heap.entries.len(), want.iter().flatten().count());
            for (i, e) in heap.entries.iter().enumerate() {
                assert_eq!(heap.place[e.vertex] as usize, i + 1, "round {round}");
            }
        }
    }

    /// The heap's integer keys order as `f64::total_cmp` and map back.
    #[test]
    fn ordered_keys_sort_as_total_cmp() {
        let values = [
            f64::NEG_INFINITY,
            -3.5,
            -f64::MIN_POSITIVE,
            -0.0,
            0.0,
            f64::MIN_POSITIVE,
            1e-300,
            0.25,
            1.0,
            1.0 + f64::EPSILON,
            7e10,
            f64::MAX,
            f64::INFINITY,
        ];
        for &a in &values {
            assert_eq!(unordered(ordered(a)).to_bits(), a.to_bits(), "{a}");
            for &b in &values {
                assert_eq!(
                    ordered(a).cmp(&ordered(b)),
                    a.total_cmp(&b),
                    "{a} against {b}"
                );
            }
        }
    }
}
