//! The lazy query: A* over unchecked edges, checking only the path found,
//! dropping what collides and searching again.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, HashMap};

use petgraph::graph::{EdgeIndex, NodeIndex};
use petgraph::visit::EdgeRef;

use kspace_types::{AsImageState, EdgeChecker, Metric, select_k_smallest};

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
    /// Edges this query found in collision.
    pub edges_invalidated: usize,
    /// Graph searches run.
    pub searches: usize,
}

const UNKNOWN: u8 = 0;
const VALID: u8 = 1;
const INVALID: u8 = 2;

/// What is known about each roadmap edge in one scene. Reuse it for every
/// query in that scene; make a new one ([`Roadmap::edge_cache`]) for a new
/// scene.
#[derive(Debug, Clone)]
pub struct EdgeCache {
    status: Vec<u8>,
}

impl EdgeCache {
    /// Edges known to be free.
    pub fn n_valid(&self) -> usize {
        self.status.iter().filter(|&&s| s == VALID).count()
    }

    /// Edges known to collide.
    pub fn n_invalid(&self) -> usize {
        self.status.iter().filter(|&&s| s == INVALID).count()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum EdgeKey {
    Real(EdgeIndex<u32>),
    FromStart(usize),
    ToGoal(usize),
}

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
struct Ctx<'a, S> {
    rm: &'a Roadmap<S>,
    start: usize,
    goal: usize,
    start_state: &'a S,
    goal_state: &'a S,
    start_out: Vec<(usize, f64)>,
    goal_in: HashMap<usize, f64>,
    virtual_status: HashMap<EdgeKey, u8>,
    heuristic: Vec<f64>,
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
            &self.rm.nodes[v]
        }
    }

    fn status(&self, cache: &EdgeCache, key: EdgeKey) -> u8 {
        match key {
            EdgeKey::Real(e) => cache.status[e.index()],
            other => self.virtual_status.get(&other).copied().unwrap_or(UNKNOWN),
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
        for e in self.rm.graph.edges(NodeIndex::new(u)) {
            f(e.target().index(), *e.weight(), EdgeKey::Real(e.id()));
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
        let reason = if self.search(cache, false).is_none() {
            NoPathReason::Disconnected
        } else {
            NoPathReason::Blocked
        };
        PrmError::NoPath {
            reason,
            edges_checked,
            edges_invalidated,
        }
    }

    /// A* from `start` to `goal`, skipping edges known invalid when
    /// `respect_invalid`. Returns the vertices, the edges and the cost.
    fn search(
        &self,
        cache: &EdgeCache,
        respect_invalid: bool,
    ) -> Option<(Vec<usize>, Vec<EdgeKey>, f64)> {
        let n_vertices = self.n() + 2;
        let mut best_g = vec![f64::INFINITY; n_vertices];
        let mut parent: Vec<Option<(usize, EdgeKey)>> = vec![None; n_vertices];
        let mut heap = BinaryHeap::new();
        best_g[self.start] = 0.0;
        heap.push(HeapEntry {
            f: self.heuristic[self.start],
            g: 0.0,
            vertex: self.start,
        });
        while let Some(HeapEntry { g, vertex: u, .. }) = heap.pop() {
            if g > best_g[u] {
                continue;
            }
            if u == self.goal {
                let mut vertices = vec![u];
                let mut edges = Vec::new();
                let mut cur = u;
                while let Some((p, key)) = parent[cur] {
                    vertices.push(p);
                    edges.push(key);
                    cur = p;
                }
                vertices.reverse();
                edges.reverse();
                return Some((vertices, edges, g));
            }
            self.for_each_out(u, |v, w, key| {
                if respect_invalid && self.status(cache, key) == INVALID {
                    return;
                }
                let cand = g + w;
                if cand < best_g[v] {
                    best_g[v] = cand;
                    parent[v] = Some((u, key));
                    heap.push(HeapEntry {
                        f: cand + self.heuristic[v],
                        g: cand,
                        vertex: v,
                    });
                }
            });
        }
        None
    }
}

impl<S: AsImageState + Clone> Roadmap<S> {
    /// A fresh edge cache for a new scene.
    pub fn edge_cache(&self) -> EdgeCache {
        EdgeCache {
            status: vec![UNKNOWN; self.graph.edge_count()],
        }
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
        metric: &dyn Metric<S>,
        use_heuristic: bool,
    ) -> Result<Ctx<'a, S>, PrmError> {
        self.check_endpoint(start)?;
        self.check_endpoint(goal)?;
        let n = self.nodes.len();
        let (start_v, start_state) = match start {
            Endpoint::Node(i) => (*i, &self.nodes[*i]),
            Endpoint::State(s) => (n, s),
        };
        let (goal_v, goal_state) = match goal {
            Endpoint::Node(i) => (*i, &self.nodes[*i]),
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
            let mut candidates = match self.insertion_candidates(s) {
                None => metric
                    .distances_from(s, &self.nodes)?
                    .into_iter()
                    .enumerate()
                    .collect(),
                Some(ids) => ids
                    .iter()
                    .copied()
                    .zip(metric.distances_from(s, &self.states_of(&ids))?)
                    .collect::<Vec<_>>(),
            };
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
        }
        let mut goal_in = HashMap::new();
        if let Endpoint::State(g) = goal {
            let candidates = match self.insertion_candidates(g) {
                None => metric
                    .distances_to(&self.nodes, g)?
                    .into_iter()
                    .enumerate()
                    .collect(),
                Some(ids) => ids
                    .iter()
                    .copied()
                    .zip(metric.distances_to(&self.states_of(&ids), g)?)
                    .collect(),
            };
            for (u, w) in select_k_smallest(candidates, self.k) {
                if !(w.is_finite() && w >= 0.0) {
                    return Err(bad(w, u, n + 1));
                }
                goal_in.insert(u, w);
            }
        }
        let mut heuristic = vec![0.0; n + 2];
        if use_heuristic && metric.is_true_metric() {
            let h = metric.distances_to(&self.nodes, goal_state)?;
            heuristic[..n].copy_from_slice(&h);
            heuristic[n] = metric.distance(start_state, goal_state)?;
            if let Some(v) = heuristic.iter().position(|h| !h.is_finite()) {
                return Err(bad(heuristic[v], v, goal_v));
            }
        }
        Ok(Ctx {
            rm: self,
            start: start_v,
            goal: goal_v,
            start_state,
            goal_state,
            start_out,
            goal_in,
            virtual_status: HashMap::new(),
            heuristic,
        })
    }

    /// The nodes an arbitrary start or goal may join: `None` for all of
    /// them, else the nearest in image space when
    /// [`Roadmap::set_insertion_candidates`] is set.
    fn insertion_candidates(&self, s: &S) -> Option<Vec<usize>> {
        let m = self
            .insertion_candidates
            .filter(|&m| m < self.nodes.len())?;
        let a = s.image_state();
        let mut top = kspace_types::TopK::new(m);
        for (i, n) in self.nodes.iter().enumerate() {
            top.push(
                i,
                kspace_types::squared_distance(a.as_flat(), n.image_state().as_flat()),
            );
        }
        Some(top.into_sorted().into_iter().map(|(i, _)| i).collect())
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

    fn set_status(&self, ctx: &mut Ctx<'_, S>, cache: &mut EdgeCache, key: EdgeKey, status: u8) {
        match key {
            EdgeKey::Real(e) => {
                cache.status[e.index()] = status;
                // The check is symmetric, so the reverse edge shares the verdict.
                if let Some(r) = self.reverse_edge(e) {
                    cache.status[r.index()] = status;
                }
            }
            other => {
                ctx.virtual_status.insert(other, status);
            }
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

    fn finish(ctx: &Ctx<'_, S>, vertices: &[usize]) -> (Vec<PathStep>, Vec<S>) {
        let n = ctx.n();
        let steps = vertices
            .iter()
            .map(|&v| match v {
                v if v == n => PathStep::Start,
                v if v == n + 1 => PathStep::Goal,
                v => PathStep::Node(v),
            })
            .collect();
        let states = vertices.iter().map(|&v| ctx.state(v).clone()).collect();
        (steps, states)
    }

    /// The paper's lazy query (Algorithm 2): search, check the path's
    /// unchecked edges, drop those that collide, search again; until a
    /// path is entirely valid.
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
        self.check_cache(cache)?;
        let mut ctx = self.context(start, goal, metric, true)?;
        self.endpoints_free(&ctx, checker)?;
        let (mut checked, mut invalidated, mut searches) = (0, 0, 0);
        loop {
            searches += 1;
            let Some((vertices, edges, cost)) = ctx.search(cache, true) else {
                return Err(ctx.no_path(cache, checked, invalidated));
            };
            // Check every unchecked edge of the path (not only up to the
            // first collision): checks cost microseconds, searches
            // milliseconds, so fewer searches win.
            let mut all_valid = true;
            for (i, &key) in edges.iter().enumerate() {
                if ctx.status(cache, key) == VALID {
                    continue;
                }
                checked += 1;
                let free = checker
                    .edge_free(ctx.state(vertices[i]), ctx.state(vertices[i + 1]))
                    .map_err(|e| PrmError::Checker(Box::new(e)))?;
                self.set_status(&mut ctx, cache, key, if free { VALID } else { INVALID });
                if !free {
                    invalidated += 1;
                    all_valid = false;
                }
            }
            if all_valid {
                tracing::debug!(searches, checked, invalidated, cost, "lazy query done");
                let (steps, states) = Self::finish(&ctx, &vertices);
                return Ok(PathResult {
                    steps,
                    states,
                    cost,
                    edges_checked: checked,
                    edges_invalidated: invalidated,
                    searches,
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
        let mut keys: Vec<(usize, usize, EdgeKey)> = self
            .graph
            .edge_references()
            .map(|e| {
                (
                    e.source().index(),
                    e.target().index(),
                    EdgeKey::Real(e.id()),
                )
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
            self.set_status(&mut ctx, cache, key, if free { VALID } else { INVALID });
        }
        match ctx.search(cache, true) {
            Some((vertices, _, cost)) => {
                let (steps, states) = Self::finish(&ctx, &vertices);
                Ok(PathResult {
                    steps,
                    states,
                    cost,
                    edges_checked: checked,
                    edges_invalidated: invalidated,
                    searches: 1,
                })
            }
            None => Err(ctx.no_path(cache, checked, invalidated)),
        }
    }
}
