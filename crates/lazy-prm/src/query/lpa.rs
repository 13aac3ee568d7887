//! Lifelong Planning A*: the lazy query's repeated searches, its queue
//! and its per-vertex values.

use super::*;

/// How far past the goal's key the search goes before it stops, relative:
/// far more than the landmark bounds' slack and rounding, far less than
/// any real difference of path lengths.
pub(super) const KEY_TOLERANCE: f64 = 1e-7;

/// An LPA* entry: key `(k1, k2)`, then the vertex, smallest first. The
/// keys are kept as [`ordered`] bits, so that the heap compares integers
/// (in the order of `f64::total_cmp`: the comparisons were a tenth of a
/// learned query at 295,247 nodes).
#[derive(Debug, Clone, Copy)]
pub(super) struct LpaEntry {
    pub(super) k1: u64,
    pub(super) k2: u64,
    pub(super) vertex: usize,
}

/// `x`'s bits, mapped so that unsigned order is `f64::total_cmp`'s.
pub(super) fn ordered(x: f64) -> u64 {
    let b = x.to_bits();
    if b >> 63 == 1 { !b } else { b | 1 << 63 }
}

/// The inverse of [`ordered`].
pub(super) fn unordered(u: u64) -> f64 {
    f64::from_bits(if u >> 63 == 1 { u & !(1 << 63) } else { !u })
}

impl LpaEntry {
    /// Whether this entry comes off the heap before `other`: the smaller
    /// key, then the smaller vertex.
    #[inline]
    pub(super) fn before(&self, other: &Self) -> bool {
        (self.k1, self.k2, self.vertex) < (other.k1, other.k2, other.vertex)
    }
}

/// LPA*'s queue: a binary heap with one entry a vertex, which moves when
/// the vertex's key changes and leaves when the vertex is consistent (a
/// heap of every key ever pushed held three to five stale entries for
/// each live one, each popped at a heap's cost). Kept in [`Vertices`];
/// cleared by removing what is left in it.
#[derive(Debug, Clone, Default)]
pub(super) struct LpaHeap {
    pub(super) entries: Vec<LpaEntry>,
    /// Each vertex's index in `entries`, plus one (0: not queued).
    pub(super) place: Vec<u32>,
}

impl LpaHeap {
    /// Empties it, for `n` vertices.
    pub(super) fn reset(&mut self, n: usize) {
        if self.place.len() == n {
            for e in &self.entries {
                self.place[e.vertex] = 0;
            }
        } else {
            self.place = vec![0; n];
        }
        self.entries.clear();
    }

    pub(super) fn peek(&self) -> Option<LpaEntry> {
        self.entries.first().copied()
    }

    /// Queues `e.vertex` with `e`'s key, or moves it there when queued.
    pub(super) fn set(&mut self, e: LpaEntry) {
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
    pub(super) fn remove(&mut self, v: usize) {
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
    pub(super) fn pop(&mut self) -> Option<LpaEntry> {
        let first = self.peek()?;
        self.remove(first.vertex);
        Some(first)
    }

    /// Puts `e` at index `i`, and records that it is there.
    pub(super) fn put(&mut self, i: usize, e: LpaEntry) {
        self.entries[i] = e;
        self.place[e.vertex] = i as u32 + 1;
    }

    pub(super) fn up(&mut self, mut i: usize) {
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

    pub(super) fn down(&mut self, mut i: usize) {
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
pub(super) struct Lpa {
    pub(super) s: Vertices,
    /// Weights of the start's edges by target, for in-edge scans.
    pub(super) start_in: HashMap<usize, f64>,
    /// The goal's in-edges, in search order (the map's order is not fixed).
    pub(super) goal_in: Vec<(usize, f64)>,
    pub(super) scratch: Vec<(usize, f64, EdgeKey)>,
    /// Node checks made at first expansion.
    pub(super) nodes_checked: usize,
    /// Entries taken off the heap by the last [`Lpa::solve`].
    pub(super) work: usize,
}

/// What [`Lpa::solve`] came to.
pub(super) enum Solved {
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
pub(super) const REPAIR_MIN_WORK: usize = 4_096;

impl Lpa {
    pub(super) fn new<S>(ctx: &Ctx<'_, S>, mut s: Vertices) -> Self {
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
    pub(super) fn usable<S>(
        ctx: &Ctx<'_, S>,
        cache: &EdgeCache,
        a: usize,
        b: usize,
        key: EdgeKey,
    ) -> bool {
        let n = ctx.n();
        ctx.status(cache, key) != INVALID
            && !(a < n && cache.nodes[a] == INVALID)
            && !(b < n && cache.nodes[b] == INVALID)
    }

    /// Queues `v` when it is inconsistent (and can reach the goal), with
    /// its current key; takes it off the queue otherwise.
    pub(super) fn push<S>(&mut self, ctx: &Ctx<'_, S>, v: usize) -> Result<(), PrmError> {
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
    pub(super) fn key<S>(&mut self, ctx: &Ctx<'_, S>, v: usize) -> Result<(f64, f64), PrmError> {
        let k2 = self.s.g(v).min(self.s.rhs(v));
        Ok((k2 + ctx.heuristic(&mut self.s, v)?, k2))
    }

    /// Recomputes `rhs(v)` from its usable in-edges, then queues it.
    pub(super) fn update<S>(
        &mut self,
        ctx: &Ctx<'_, S>,
        cache: &EdgeCache,
        v: usize,
    ) -> Result<(), PrmError> {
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
    pub(super) fn solve<S, C: EdgeChecker<S>>(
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
    pub(super) fn update_through<S>(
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
    pub(super) slots: Vec<[u64; 5]>,
    pub(super) generation: u64,
    /// LPA*'s queue ([`Lpa`]).
    pub(super) heap: LpaHeap,
}

pub(super) const G: usize = 0;
pub(super) const RHS: usize = 1;
pub(super) const H: usize = 2;
pub(super) const BACK: usize = 3;
pub(super) const STAMP: usize = 4;

impl Vertices {
    /// Forgets every value; sized for `n` vertices (the roadmap's nodes,
    /// then the start and the goal state).
    pub(super) fn reset(&mut self, n: usize) {
        if self.slots.len() != n {
            self.slots = vec![[0; 5]; n];
            self.generation = 0;
        }
        self.generation += 1;
        self.heap.reset(n);
    }

    pub(super) fn fresh(&self, v: usize) -> bool {
        self.slots[v][STAMP] == self.generation
    }

    pub(super) fn touch(&mut self, v: usize) {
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

    pub(super) fn value(&self, v: usize, field: usize, unset: f64) -> f64 {
        let slot = &self.slots[v];
        if slot[STAMP] == self.generation {
            f64::from_bits(slot[field])
        } else {
            unset
        }
    }

    pub(super) fn g(&self, v: usize) -> f64 {
        self.value(v, G, f64::INFINITY)
    }

    pub(super) fn rhs(&self, v: usize) -> f64 {
        self.value(v, RHS, f64::INFINITY)
    }

    pub(super) fn back(&self, v: usize) -> Option<(usize, EdgeKey)> {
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

    pub(super) fn h(&self, v: usize) -> f64 {
        self.value(v, H, f64::NAN)
    }

    pub(super) fn set_g(&mut self, v: usize, x: f64) {
        self.touch(v);
        self.slots[v][G] = x.to_bits();
    }

    pub(super) fn set_rhs(&mut self, v: usize, x: f64) {
        self.touch(v);
        self.slots[v][RHS] = x.to_bits();
    }

    pub(super) fn set_back(&mut self, v: usize, x: Option<(usize, EdgeKey)>) {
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

    pub(super) fn set_h(&mut self, v: usize, x: f64) {
        self.touch(v);
        self.slots[v][H] = x.to_bits();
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
