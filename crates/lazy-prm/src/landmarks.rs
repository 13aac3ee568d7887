//! Landmark lower bounds (ALT): an admissible A* heuristic for any
//! non-negative edge weights, learned and directed ones included.
//!
//! For a landmark `l`, `from[v]` is the roadmap distance from `l` to `v`
//! and `to[v]` the distance from `v` to `l`, both in the obstacle-free
//! roadmap. By the triangle inequality the distance from `v` to a goal `g`
//! is at least `from[g] - from[v]` and at least `to[v] - to[g]`. Removing
//! edges (what obstacles do) only lengthens paths, so the bounds hold in
//! every scene.
//!
//! The bounds need less than true distances: any potentials with
//! `from[b] <= from[a] + w` and `to[a] <= w + to[b]` on every edge
//! `a -> b` of weight `w` give lower bounds. That is what
//! [`Landmarks::validate`] checks, so a loaded file cannot make a query
//! return a longer path than the shortest.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use petgraph::graph::DiGraph;

use crate::roadmap::{Adjacency, Arc};

/// Relative slack taken off every bound, so rounding in the sums of
/// edge weights never makes a bound exceed the true distance.
const SLACK: f64 = 1e-9;

/// Edges from which [`Landmarks::validate`] checks on two threads (a
/// roadmap of about 4,000 nodes).
const PARALLEL_EDGES: usize = 100_000;

/// Landmark distances of a roadmap, node-major (`from[v * L + l]`).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Landmarks {
    /// The landmark nodes.
    pub(crate) nodes: Vec<u32>,
    /// Distance from each landmark to each node (`+inf`: unreachable).
    pub(crate) from: Vec<f64>,
    /// Distance from each node to each landmark; `None` for an undirected
    /// roadmap, where it equals `from`.
    pub(crate) to: Option<Vec<f64>>,
}

/// A goal's landmark values, for one query.
#[derive(Debug, Clone)]
pub(crate) struct GoalBounds {
    /// `from[g]` per landmark.
    from: Vec<f64>,
    /// `to[g]` per landmark; `NaN` where no finite value is known.
    to: Vec<f64>,
}

#[derive(Clone, Copy, PartialEq)]
struct Entry(f64, u32);

impl Eq for Entry {}
impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Entry {
    /// Reversed for a min-heap; ties by node index.
    fn cmp(&self, other: &Self) -> Ordering {
        other.0.total_cmp(&self.0).then(other.1.cmp(&self.1))
    }
}

/// Shortest distances from `source` (`+inf`: unreachable) along the
/// arcs `rows(u)` leaving each node `u`: the out-rows for distances from
/// it, the in-rows for distances to it.
fn dijkstra<'a>(n: usize, rows: impl Fn(usize) -> &'a [Arc], source: usize) -> Vec<f64> {
    let mut dist = vec![f64::INFINITY; n];
    let mut heap = BinaryHeap::new();
    dist[source] = 0.0;
    heap.push(Entry(0.0, source as u32));
    while let Some(Entry(d, u)) = heap.pop() {
        let u = u as usize;
        if d > dist[u] {
            continue;
        }
        for arc in rows(u) {
            let cand = d + arc.weight;
            if cand < dist[arc.node as usize] {
                dist[arc.node as usize] = cand;
                heap.push(Entry(cand, arc.node));
            }
        }
    }
    dist
}

impl Landmarks {
    /// Chooses up to `count` landmarks far apart (each the node farthest
    /// from those chosen; an unreachable node counts as farthest, so every
    /// component gets one while landmarks last) and computes their
    /// distances. Deterministic.
    pub(crate) fn compute(rows: &Adjacency, directed: bool, count: usize) -> Self {
        let n = rows.n_nodes();
        let count = count.min(n);
        // The rows number nodes in search order; the distances are kept
        // by graph node.
        let by_node = |dist: Vec<f64>| (0..n).map(|v| dist[rows.rank(v)]).collect::<Vec<f64>>();
        let from_node = |v| by_node(dijkstra(n, |u| rows.out(u), rows.rank(v)));
        let to_node = |v| by_node(dijkstra(n, |u| rows.inc(u), rows.rank(v)));
        let mut nodes = Vec::with_capacity(count);
        let mut from_cols: Vec<Vec<f64>> = Vec::with_capacity(count);
        let mut to_cols: Vec<Vec<f64>> = Vec::with_capacity(count);
        // How far each node is from the landmarks chosen so far.
        let mut nearest = if count > 0 { from_node(0) } else { Vec::new() };
        for _ in 0..count {
            let Some(next) = far_node(&nearest, &nodes) else {
                break;
            };
            let from = from_node(next);
            let to = directed.then(|| to_node(next));
            if nodes.is_empty() {
                nearest.fill(f64::INFINITY);
            }
            for v in 0..n {
                let d = from[v] + to.as_ref().map_or(0.0, |t| t[v]);
                nearest[v] = nearest[v].min(d);
            }
            nodes.push(next as u32);
            from_cols.push(from);
            if let Some(t) = to {
                to_cols.push(t);
            }
        }
        let l = nodes.len();
        let interleave = |cols: &[Vec<f64>]| {
            let mut out = vec![0.0; n * l];
            for (j, col) in cols.iter().enumerate() {
                for (v, &d) in col.iter().enumerate() {
                    out[v * l + j] = d;
                }
            }
            out
        };
        Self {
            from: interleave(&from_cols),
            to: directed.then(|| interleave(&to_cols)),
            nodes,
        }
    }

    /// The same values with nodes numbered by search position (`rows`'
    /// order), for the searches.
    pub(crate) fn in_search_order(&self, rows: &Adjacency) -> Self {
        let l = self.len();
        let permute = |values: &[f64]| {
            let mut out = Vec::with_capacity(values.len());
            for v in 0..rows.n_nodes() {
                let id = rows.id(v);
                out.extend_from_slice(&values[id * l..(id + 1) * l]);
            }
            out
        };
        Self {
            nodes: self
                .nodes
                .iter()
                .map(|&v| rows.rank(v as usize) as u32)
                .collect(),
            from: permute(&self.from),
            to: self.to.as_deref().map(permute),
        }
    }

    /// Number of landmarks.
    pub(crate) fn len(&self) -> usize {
        self.nodes.len()
    }

    fn to_values(&self) -> &[f64] {
        self.to.as_deref().unwrap_or(&self.from)
    }

    /// Checks the distances against the graph: sizes, values, a landmark's
    /// distance to itself, and the edge inequalities that make the bounds
    /// admissible. Returns what is wrong.
    pub(crate) fn validate(
        &self,
        graph: &DiGraph<(), f64, u32>,
        directed: bool,
    ) -> Result<(), String> {
        let (n, l) = (graph.node_count(), self.nodes.len());
        if l > n {
            return Err(format!("{l} landmarks for {n} nodes"));
        }
        if self.to.is_some() != directed {
            return Err(if directed {
                "a directed roadmap's landmarks lack the distances to them".into()
            } else {
                "an undirected roadmap's landmarks carry distances in both directions".into()
            });
        }
        for (name, values) in [("from", self.from.as_slice()), ("to", self.to_values())] {
            if values.len() != n * l {
                return Err(format!(
                    "{} landmark distances ({name}) for {n} nodes and {l} landmarks",
                    values.len()
                ));
            }
            if let Some(i) = values.iter().position(|d| d.is_nan() || *d < 0.0) {
                return Err(format!(
                    "landmark distance ({name}) {} of node {}",
                    values[i],
                    i / l.max(1)
                ));
            }
        }
        for (j, &node) in self.nodes.iter().enumerate() {
            let v = node as usize;
            if v >= n {
                return Err(format!("landmark {j} is node {v} ({n} nodes)"));
            }
            if self.from[v * l + j] != 0.0 || self.to_values()[v * l + j] != 0.0 {
                return Err(format!(
                    "landmark {j} (node {v}) is not at distance 0 from itself"
                ));
            }
        }
        let to = self.to_values();
        // Every edge against every landmark, without a branch a landmark
        // (the compiler vectorises the rows); the landmark is found only
        // for the message.
        let fits = |a: usize, b: usize, w: f64| {
            let (fa, fb) = (&self.from[a * l..][..l], &self.from[b * l..][..l]);
            let (ta, tb) = (&to[a * l..][..l], &to[b * l..][..l]);
            let mut bad = false;
            for j in 0..l {
                bad |= (fb[j] > fa[j] + w) | (ta[j] > w + tb[j]);
            }
            !bad
        };
        // The first edge that breaks a bound, in order; a large roadmap's
        // second half on a second thread (when one can be had).
        let edges = graph.raw_edges();
        let first_bad = |chunk: &[petgraph::graph::Edge<f64, u32>], offset: usize| {
            chunk
                .iter()
                .position(|e| !fits(e.source().index(), e.target().index(), e.weight))
                .map(|i| i + offset)
        };
        let bad = if edges.len() < PARALLEL_EDGES {
            first_bad(edges, 0)
        } else {
            let (lo, hi) = edges.split_at(edges.len() / 2);
            std::thread::scope(|s| {
                let other = std::thread::Builder::new().spawn_scoped(s, || first_bad(hi, lo.len()));
                let first = first_bad(lo, 0);
                let second = match other {
                    Ok(h) => h.join().unwrap_or_else(|_| first_bad(hi, lo.len())),
                    Err(_) => first_bad(hi, lo.len()),
                };
                first.or(second)
            })
        };
        if let Some(i) = bad {
            let e = &edges[i];
            let (a, b, w) = (e.source().index(), e.target().index(), e.weight);
            let j = (0..l)
                .find(|&j| {
                    self.from[b * l + j] > self.from[a * l + j] + w
                        || to[a * l + j] > w + to[b * l + j]
                })
                .unwrap_or(0);
            return Err(format!(
                "landmark {j}'s distances do not fit edge {a} -> {b} (weight {w})"
            ));
        }
        Ok(())
    }

    /// The landmark values of node `g`.
    pub(crate) fn goal_node(&self, g: usize) -> GoalBounds {
        let l = self.len();
        GoalBounds {
            from: self.from[g * l..(g + 1) * l].to_vec(),
            to: self.to_values()[g * l..(g + 1) * l].to_vec(),
        }
    }

    /// The landmark values of a goal that is not a node, reached from the
    /// nodes `into` by edges of the given weights: `from[g]` is the least
    /// `from[u] + w`; `to[g]` the largest `to[u] - w`, which keeps every
    /// edge into the goal within the bounds' inequalities (unknown when
    /// some `to[u]` is infinite).
    pub(crate) fn goal_state(
        &self,
        into: impl Iterator<Item = (usize, f64)> + Clone,
    ) -> GoalBounds {
        let l = self.len();
        let to = self.to_values();
        let from_g = (0..l)
            .map(|j| {
                into.clone()
                    .map(|(u, w)| self.from[u * l + j] + w)
                    .fold(f64::INFINITY, f64::min)
            })
            .collect();
        let to_g = (0..l)
            .map(|j| {
                let mut best = f64::NEG_INFINITY;
                for (u, w) in into.clone() {
                    let t = to[u * l + j];
                    if !t.is_finite() {
                        return f64::NAN;
                    }
                    best = best.max(t - w);
                }
                if best.is_finite() { best } else { f64::NAN }
            })
            .collect();
        GoalBounds {
            from: from_g,
            to: to_g,
        }
    }

    /// A lower bound on the distance from node `v` to the goal; `+inf`
    /// when `v` cannot reach it.
    pub(crate) fn bound(&self, goal: &GoalBounds, v: usize) -> f64 {
        let l = self.len();
        let from_v = &self.from[v * l..(v + 1) * l];
        let to_v = &self.to_values()[v * l..(v + 1) * l];
        let mut best = 0.0f64;
        for j in 0..l {
            let (fg, fv) = (goal.from[j], from_v[j]);
            if fv.is_finite() {
                if fg.is_infinite() {
                    // The landmark reaches v but not the goal: neither
                    // does v.
                    return f64::INFINITY;
                }
                best = best.max(fg - fv - SLACK * (fg + fv));
            }
            let (tv, tg) = (to_v[j], goal.to[j]);
            if tg.is_finite() {
                if tv.is_infinite() {
                    // The goal reaches the landmark but v does not: v
                    // cannot reach the goal.
                    return f64::INFINITY;
                }
                best = best.max(tv - tg - SLACK * (tv + tg.abs()));
            }
        }
        best
    }
}

/// The node farthest from the landmarks chosen (largest `nearest`,
/// unreachable first, ties to the smallest index), not already chosen.
fn far_node(nearest: &[f64], chosen: &[u32]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (v, &d) in nearest.iter().enumerate() {
        if chosen.contains(&(v as u32)) {
            continue;
        }
        if best.is_none_or(|(_, b)| d > b) {
            best = Some((v, d));
        }
    }
    best.map(|(v, _)| v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use petgraph::graph::NodeIndex;

    /// A path of `n` nodes, edges of weight 1 both ways (in node order),
    /// and one landmark at node 0 with the exact distances.
    fn path(n: usize) -> (DiGraph<(), f64, u32>, Landmarks) {
        let mut g = DiGraph::<(), f64, u32>::with_capacity(n, 2 * n);
        for _ in 0..n {
            g.add_node(());
        }
        for v in 1..n {
            g.add_edge(NodeIndex::new(v - 1), NodeIndex::new(v), 1.0);
            g.add_edge(NodeIndex::new(v), NodeIndex::new(v - 1), 1.0);
        }
        let from: Vec<f64> = (0..n).map(|v| v as f64).collect();
        let l = Landmarks {
            nodes: vec![0],
            to: Some(from.clone()),
            from,
        };
        (g, l)
    }

    #[test]
    fn validation_names_the_first_edge_that_breaks_a_bound_on_one_thread_or_two() {
        for n in [1_000, 3 * PARALLEL_EDGES / 4] {
            let (g, l) = path(n);
            assert!(l.validate(&g, true).is_ok(), "{n} nodes");
            // Node 3n/4's distance from the landmark too large: edge
            // 3n/4 - 1 -> 3n/4 (in the second half) breaks it...
            let mut late = l.clone();
            late.from[3 * n / 4] += 10.0;
            let err = late.validate(&g, true).unwrap_err();
            let want = format!("edge {} -> {} ", 3 * n / 4 - 1, 3 * n / 4);
            assert!(err.contains(&want), "{n} nodes: {err}");
            // ...but with node n/4's broken too, the first in order is named.
            late.from[n / 4] += 10.0;
            let err = late.validate(&g, true).unwrap_err();
            let want = format!("edge {} -> {} ", n / 4 - 1, n / 4);
            assert!(err.contains(&want), "{n} nodes: {err}");
        }
    }
}
