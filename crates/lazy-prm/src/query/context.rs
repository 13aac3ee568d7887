//! One query's context: its start and goal joined to the roadmap as two
//! more vertices, their edges, and the eager search over them.

use super::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub(super) enum EdgeKey {
    /// A roadmap edge, by its slot in the search rows
    /// ([`crate::roadmap::Arc::edge`]).
    Real(usize),
    FromStart(usize),
    ToGoal(usize),
}

/// A path found: its vertices, its edges and its cost.
pub(super) type Found = (Vec<usize>, Vec<EdgeKey>, f64);

#[derive(Debug, Clone, Copy)]
pub(super) struct HeapEntry {
    pub(super) f: f64,
    pub(super) g: f64,
    pub(super) vertex: usize,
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
pub(super) struct Ctx<'a, S> {
    pub(super) rm: &'a Roadmap<S>,
    pub(super) rows: &'a Adjacency,
    pub(super) view: &'a SearchView<S>,
    pub(super) start: usize,
    pub(super) goal: usize,
    pub(super) start_state: &'a S,
    pub(super) goal_state: &'a S,
    pub(super) start_out: Vec<(usize, f64)>,
    pub(super) goal_in: HashMap<usize, f64>,
    pub(super) virtual_status: HashMap<EdgeKey, u8>,
    /// The metric, when it is a true metric whose distance to the goal
    /// bounds the path length.
    pub(super) metric_bound: Option<&'a dyn Metric<S>>,
    /// The goal's landmark values, when the roadmap has landmarks.
    pub(super) goal_bounds: Option<GoalBounds>,
}

impl<'a, S> Ctx<'a, S> {
    pub(super) fn n(&self) -> usize {
        self.rm.nodes.len()
    }

    pub(super) fn start_vertex(&self) -> usize {
        self.n()
    }

    pub(super) fn goal_vertex(&self) -> usize {
        self.n() + 1
    }

    pub(super) fn state(&self, v: usize) -> &S {
        if v == self.start_vertex() {
            self.start_state
        } else if v == self.goal_vertex() {
            self.goal_state
        } else {
            &self.view.states[v]
        }
    }

    /// The node id of vertex `v` (the start and goal states keep theirs).
    pub(super) fn id(&self, v: usize) -> usize {
        if v < self.n() { self.rows.id(v) } else { v }
    }

    /// Whether the start and the goal are one vertex or joined by an edge
    /// of their own (from a start state straight to a goal state).
    pub(super) fn ends_joined(&self) -> bool {
        self.start == self.goal || self.start_out.iter().any(|&(v, _)| v == self.goal)
    }

    /// The roadmap nodes a path leaves the start by: its node, or its
    /// state's neighbours.
    pub(super) fn start_nodes(&self) -> Vec<usize> {
        if self.start < self.n() {
            vec![self.start]
        } else {
            self.start_out.iter().map(|&(v, _)| v).collect()
        }
    }

    /// The roadmap nodes a path reaches the goal by: its node, or its
    /// state's neighbours, in search order.
    pub(super) fn goal_nodes(&self) -> Vec<usize> {
        if self.goal < self.n() {
            vec![self.goal]
        } else {
            let mut nodes: Vec<usize> = self.goal_in.keys().copied().collect();
            nodes.sort_unstable();
            nodes
        }
    }

    pub(super) fn status(&self, cache: &EdgeCache, key: EdgeKey) -> u8 {
        match key {
            EdgeKey::Real(e) => cache.status[e],
            other => self.virtual_status.get(&other).copied().unwrap_or(UNKNOWN),
        }
    }

    /// Records the verdict on edge `key` from `a` to `b`.
    pub(super) fn set_status(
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

    /// Checks the unchecked edges of a path the search found, every one
    /// and not only up to the first collision: checks cost microseconds,
    /// searches more, so fewer searches win. Extra checks never change
    /// the answer: the path returned is still the shortest whose every
    /// part was checked. (Every node on the path was checked when the
    /// search expanded it.) The vertices whose in-edges changed go to
    /// `changed`; returns the edges checked and the edges found blocked.
    pub(super) fn check_path<C: EdgeChecker<S>>(
        &mut self,
        cache: &mut EdgeCache,
        checker: &C,
        vertices: &[usize],
        edges: &[EdgeKey],
        changed: &mut Vec<usize>,
    ) -> Result<(usize, usize), PrmError> {
        let n = self.n();
        let (mut checked, mut invalidated) = (0, 0);
        for (i, &key) in edges.iter().enumerate() {
            let (a, b) = (vertices[i], vertices[i + 1]);
            let node_bad = |v: usize| v < n && cache.nodes[v] == INVALID;
            if self.status(cache, key) == VALID || node_bad(a) || node_bad(b) {
                continue;
            }
            checked += 1;
            let free = checker
                .edge_free(self.state(a), self.state(b))
                .map_err(|e| PrmError::Checker(Box::new(e)))?;
            self.set_status(cache, key, (a, b), if free { VALID } else { INVALID });
            if !free {
                invalidated += 1;
                changed.push(b);
                if matches!(key, EdgeKey::Real(_)) {
                    // The reverse edge shares the verdict.
                    changed.push(a);
                }
            }
        }
        Ok((checked, invalidated))
    }

    pub(super) fn for_each_out(&self, u: usize, mut f: impl FnMut(usize, f64, EdgeKey)) {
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
    pub(super) fn no_path(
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
    pub(super) fn no_path_with(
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
    pub(super) fn heuristic(&self, s: &mut Vertices, v: usize) -> Result<f64, PrmError> {
        let cached = s.h(v);
        if !cached.is_nan() {
            return Ok(cached);
        }
        let h = self.bound(v)?;
        s.set_h(v, h);
        Ok(h)
    }

    /// [`Ctx::heuristic`] uncached.
    pub(super) fn bound(&self, v: usize) -> Result<f64, PrmError> {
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
    pub(super) fn search(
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
