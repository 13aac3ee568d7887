//! [`Roadmap`]: the graph of dataset states and their k-nearest edges.

use std::collections::HashSet;

use petgraph::graph::{DiGraph, NodeIndex};
use petgraph::visit::EdgeRef;
use serde::Serialize;

use kspace_types::{AsImageState, KNearest, Metric};

use crate::PrmError;

/// How to build a roadmap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BuildConfig {
    /// Neighbours per node (the paper: 25).
    pub k: usize,
    /// For an asymmetric metric: also add the reverse of every k-nearest
    /// edge, weighted by the metric in that direction, so a node that is
    /// near others can also be left towards them. (A symmetric metric's
    /// roadmap is undirected and always has both.)
    pub bidirectional: bool,
    /// Landmarks for the query's A* lower bounds ([`Roadmap::set_landmarks`];
    /// 0: none, so queries under a metric that is not a true metric are
    /// Dijkstra searches).
    pub landmarks: usize,
    /// Also join each node to this many of its nearest in image space,
    /// those edges weighted by the roadmap's metric like the rest (0:
    /// none). Under another metric than image space this keeps the image
    /// roadmap's edges (at the same `k`) as candidates: the roadmap then
    /// connects wherever the image roadmap does, and its searches still
    /// prefer what its own metric calls short.
    pub image_neighbours: usize,
}

/// Landmarks a roadmap gets by default.
pub const DEFAULT_LANDMARKS: usize = 16;

/// The most landmarks a roadmap may have.
pub const MAX_LANDMARKS: usize = 256;

/// About how many bytes building a roadmap takes at its peak: the
/// neighbour lists, the graph with both directions of every edge and the
/// set that deduplicates them, the nodes and the landmark distances.
pub fn estimated_build_bytes(
    n_nodes: usize,
    n_keypoints: usize,
    k: usize,
    landmarks: usize,
) -> u64 {
    let (n, k) = (n_nodes as u64, k as u64);
    let edges = 2 * n * k;
    let per_edge = 24 + 16 + 16; // petgraph edge, dedup set entry, neighbour list
    let per_node = 16 * n_keypoints as u64 + 96 + 16 * landmarks as u64 + 16;
    edges * per_edge + n * per_node
}

/// The memory the system says is available (Linux's `MemAvailable`);
/// `None` where it cannot tell.
fn available_memory_bytes() -> Option<u64> {
    let info = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kb: u64 = info
        .lines()
        .find(|l| l.starts_with("MemAvailable:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kb * 1024)
}

impl Default for BuildConfig {
    fn default() -> Self {
        Self {
            k: 25,
            bidirectional: true,
            landmarks: DEFAULT_LANDMARKS,
            image_neighbours: 0,
        }
    }
}

/// Counts that describe a roadmap.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoadmapStats {
    /// Nodes.
    pub n_nodes: usize,
    /// Directed edges (an undirected edge counts twice).
    pub n_directed_edges: usize,
    /// Mean out-degree.
    pub mean_out_degree: f64,
    /// Weakly connected components.
    pub n_components: usize,
    /// Landmarks of the A* lower bounds.
    pub n_landmarks: usize,
    /// Smallest, mean and largest edge weight.
    pub weight_min_mean_max: [f64; 3],
}

/// A roadmap over states `S`.
///
/// Stored as a directed petgraph graph: an undirected roadmap (symmetric
/// metric) holds both directions of every edge, with equal weights.
///
/// **Invariant:** every weight is finite and >= 0, and every node has the
/// same keypoint count. Checked by [`Roadmap::build`] and on load.
#[derive(Debug, Clone)]
pub struct Roadmap<S> {
    pub(crate) nodes: Vec<S>,
    pub(crate) graph: DiGraph<(), f64, u32>,
    pub(crate) metric: String,
    pub(crate) directed: bool,
    pub(crate) k: usize,
    pub(crate) n_keypoints: usize,
    pub(crate) info: crate::RoadmapInfo,
    pub(crate) insertion_candidates: Option<usize>,
    /// [`Roadmap::set_repair_factor`].
    pub(crate) repair_factor: usize,
    pub(crate) landmarks: Option<crate::landmarks::Landmarks>,
    /// The graph's edges again, in compressed rows, for the searches and
    /// the landmarks' Dijkstra runs: built on first use
    /// ([`Roadmap::adjacency`]: by the landmarks when a roadmap is built,
    /// by the first query when it is loaded), so loading, inspecting and
    /// saving do not pay for them.
    pub(crate) adjacency: std::sync::OnceLock<Adjacency>,
    /// Weak components, built on first use (by the first query that
    /// finds no path).
    pub(crate) components: std::sync::OnceLock<Components>,
    /// The states and landmark values in the rows' search order, built
    /// with the roadmap or by a loaded roadmap's first query
    /// ([`Roadmap::search_view`]).
    pub(crate) search: std::sync::OnceLock<SearchView<S>>,
    /// The nodes' image states in a k-d tree, by node id, for joining
    /// start and goal states: built with the roadmap, or by a loaded
    /// roadmap's first query with one ([`Roadmap::image_index`]).
    pub(crate) image_index: std::sync::OnceLock<kspace_types::KdTree>,
}

/// What the searches read by node, in the rows' search order
/// ([`Adjacency`]): the states (for node checks and the metric's bound)
/// and the landmark values. A copy: the roadmap's own stay in its node
/// order.
#[derive(Debug, Clone)]
pub(crate) struct SearchView<S> {
    pub(crate) states: Vec<S>,
    pub(crate) landmarks: Option<crate::landmarks::Landmarks>,
}

/// The roadmap's weakly connected components, and whether they decide
/// reachability: when every edge's reverse is an edge too (always so for
/// an undirected roadmap), a node reaches exactly the nodes of its
/// component. Either way, nodes of different components never reach
/// each other.
#[derive(Debug, Clone)]
pub(crate) struct Components {
    label: Vec<u32>,
    symmetric: bool,
}

impl Components {
    fn of(adjacency: &Adjacency, n: usize, directed: bool) -> Self {
        let mut parent: Vec<u32> = (0..n as u32).collect();
        fn find(parent: &mut [u32], mut x: u32) -> u32 {
            while parent[x as usize] != x {
                let up = parent[parent[x as usize] as usize];
                parent[x as usize] = up;
                x = up;
            }
            x
        }
        for a in 0..n {
            for arc in adjacency.out(a) {
                let (ra, rb) = (find(&mut parent, a as u32), find(&mut parent, arc.node));
                if ra != rb {
                    parent[ra.max(rb) as usize] = ra.min(rb);
                }
            }
        }
        let label = (0..n as u32).map(|v| find(&mut parent, v)).collect();
        // An undirected roadmap holds both directions of every edge by
        // construction (its file lists each once); a directed one is
        // symmetric when every edge's reverse is an edge: when each node's
        // out-neighbours are among its in-neighbours. One pass of marks,
        // no sorting (sorting each node's two rows took most of the first
        // query without a path on a 295,000-node learned roadmap).
        let symmetric = !directed || {
            let mut is_in = vec![u32::MAX; n];
            (0..n).all(|v| {
                for a in adjacency.inc(v) {
                    is_in[a.node as usize] = v as u32;
                }
                adjacency
                    .out(v)
                    .iter()
                    .all(|a| is_in[a.node as usize] == v as u32)
            })
        };
        Self { label, symmetric }
    }

    /// Whether some node of `from` reaches some node of `to`, when the
    /// components can tell: `Some(false)` when none shares a component,
    /// `Some(true)` when one does and the roadmap is symmetric.
    pub(crate) fn reach(
        &self,
        from: impl IntoIterator<Item = usize>,
        to: impl IntoIterator<Item = usize>,
    ) -> Option<bool> {
        let mut labels: Vec<u32> = from.into_iter().map(|v| self.label[v]).collect();
        labels.sort_unstable();
        let shared = to
            .into_iter()
            .any(|v| labels.binary_search(&self.label[v]).is_ok());
        match (shared, self.symmetric) {
            (false, _) => Some(false),
            (true, true) => Some(true),
            (true, false) => None,
        }
    }
}

/// One edge seen from one of its ends: the other end (a search
/// position), the edge's slot and its weight.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Arc {
    pub(crate) node: u32,
    /// The edge's slot, in either row: numbered along the out-rows, so a
    /// node's out-edges hold neighbouring slots; where an edge cache keeps
    /// its status ([`Adjacency::graph_edge`] gives its graph index).
    pub(crate) edge: u32,
    pub(crate) weight: f64,
}

/// Out- and in-edges of every node in compressed rows (contiguous slices,
/// each sorted by the other end's search position): the searches walk
/// them instead of petgraph's linked edge lists, whose edges of one node
/// lie scattered over the whole edge array.
///
/// The rows number the nodes in their own **search order**, breadth first
/// over the graph, so that a node's neighbours lie near it in every array
/// the searches index by node (rows, marks, distances, states, landmark
/// values). A collection's nodes come in the order they were recorded,
/// and at 295,000 nodes almost every neighbour lay thousands of rows away:
/// most of a query's time was cache misses. [`Adjacency::rank`] and
/// [`Adjacency::id`] translate. Edges are numbered along the out-rows
/// (a node's out-edges hold neighbouring slots); [`Adjacency::graph_edge`]
/// translates.
#[derive(Debug, Clone)]
pub(crate) struct Adjacency {
    out_start: Vec<usize>,
    out: Vec<Arc>,
    in_start: Vec<usize>,
    inc: Vec<Arc>,
    /// Graph node of each search position.
    order: Vec<u32>,
    /// Search position of each graph node.
    rank: Vec<u32>,
    /// Graph index of the edge at each out-row place.
    edge_ids: Vec<u32>,
}

/// From this many edges on, [`Adjacency::of`] builds the out- and in-rows
/// on two threads.
const PARALLEL_ROWS: usize = 100_000;

/// Where each of `n` rows starts (`n + 1` offsets) when each key of
/// `keys` puts one entry in its row.
fn row_starts(n: usize, keys: impl Iterator<Item = usize>) -> Vec<usize> {
    let mut start = vec![0usize; n + 1];
    for k in keys {
        start[k + 1] += 1;
    }
    for v in 0..n {
        start[v + 1] += start[v];
    }
    start
}

/// The graph's nodes breadth first along out-edges (in petgraph's order),
/// from each node not yet reached in turn: a deterministic order in which
/// neighbours lie close.
fn breadth_first_order(graph: &DiGraph<(), f64, u32>) -> Vec<u32> {
    let n = graph.node_count();
    let edges = graph.raw_edges();
    // The out-targets in compressed rows: a fifth of the full rows' size.
    let start = row_starts(n, edges.iter().map(|e| e.source().index()));
    let mut fill = start.clone();
    let mut targets = vec![0u32; edges.len()];
    for e in edges.iter().rev() {
        let slot = &mut fill[e.source().index()];
        targets[*slot] = e.target().index() as u32;
        *slot += 1;
    }
    drop(fill);
    let mut order = Vec::with_capacity(n);
    let mut seen = vec![false; n];
    for root in 0..n {
        if seen[root] {
            continue;
        }
        seen[root] = true;
        let mut head = order.len();
        order.push(root as u32);
        while head < order.len() {
            let u = order[head] as usize;
            head += 1;
            for &v in &targets[start[u]..start[u + 1]] {
                if !seen[v as usize] {
                    seen[v as usize] = true;
                    order.push(v);
                }
            }
        }
    }
    order
}

impl Adjacency {
    /// The rows of `graph` in search order, from its edge array
    /// (sequential, not its linked lists); each row sorted by search
    /// position.
    pub(crate) fn of(graph: &DiGraph<(), f64, u32>) -> Self {
        let n = graph.node_count();
        let order = breadth_first_order(graph);
        let mut rank = vec![0u32; n];
        for (r, &v) in order.iter().enumerate() {
            rank[v as usize] = r as u32;
        }
        let edges = graph.raw_edges();
        let starts = |end: fn(&petgraph::graph::Edge<f64, u32>) -> usize| {
            row_starts(n, edges.iter().map(|e| rank[end(e)] as usize))
        };
        let blank = Arc {
            node: 0,
            edge: 0,
            weight: 0.0,
        };
        let (out_start, in_start) = (
            starts(|e| e.source().index()),
            starts(|e| e.target().index()),
        );
        // Every edge's slot along the out-rows (filled from the last
        // edge, so each row's first slots hold its newest edges).
        let mut fill = out_start.clone();
        let mut slot_of = vec![0u32; edges.len()];
        for (i, e) in edges.iter().enumerate().rev() {
            let slot = &mut fill[rank[e.source().index()] as usize];
            slot_of[i] = *slot as u32;
            *slot += 1;
        }
        drop(fill);
        let out_rows = || {
            let mut out = vec![blank; edges.len()];
            let mut edge_ids = vec![0u32; edges.len()];
            for (i, e) in edges.iter().enumerate() {
                let slot = slot_of[i] as usize;
                out[slot] = Arc {
                    node: rank[e.target().index()],
                    edge: slot as u32,
                    weight: e.weight,
                };
                edge_ids[slot] = i as u32;
            }
            for v in 0..n {
                out[out_start[v]..out_start[v + 1]].sort_by_key(|a| a.node);
            }
            (out, edge_ids)
        };
        let in_rows = || {
            let mut fill = in_start.clone();
            let mut inc = vec![blank; edges.len()];
            for (i, e) in edges.iter().enumerate().rev() {
                let slot = &mut fill[rank[e.target().index()] as usize];
                inc[*slot] = Arc {
                    node: rank[e.source().index()],
                    edge: slot_of[i],
                    weight: e.weight,
                };
                *slot += 1;
            }
            for v in 0..n {
                inc[in_start[v]..in_start[v + 1]].sort_by_key(|a| a.node);
            }
            inc
        };
        // The two kinds of row on two threads for a large roadmap (0.5 s
        // on one at 295,000 nodes, most of it writes scattered over the
        // rows), when a second thread can be had.
        let ((out, edge_ids), inc) = if edges.len() < PARALLEL_ROWS {
            (out_rows(), in_rows())
        } else {
            std::thread::scope(|s| {
                let other = std::thread::Builder::new().spawn_scoped(s, in_rows);
                let out = out_rows();
                let inc = match other {
                    Ok(h) => h.join().unwrap_or_else(|_| in_rows()),
                    Err(_) => in_rows(),
                };
                (out, inc)
            })
        };
        Self {
            out_start,
            out,
            in_start,
            inc,
            order,
            rank,
            edge_ids,
        }
    }

    /// Number of nodes.
    pub(crate) fn n_nodes(&self) -> usize {
        self.out_start.len() - 1
    }

    /// The search position of graph node `v`.
    pub(crate) fn rank(&self, v: usize) -> usize {
        self.rank[v] as usize
    }

    /// The graph node at search position `v`.
    pub(crate) fn id(&self, v: usize) -> usize {
        self.order[v] as usize
    }

    /// The out-edges of the node at search position `v`.
    pub(crate) fn out(&self, v: usize) -> &[Arc] {
        &self.out[self.out_start[v]..self.out_start[v + 1]]
    }

    /// The slot of the edge `a -> b` (search positions), found among the
    /// in-edges of `b`.
    pub(crate) fn edge(&self, a: usize, b: usize) -> Option<usize> {
        self.inc(b)
            .iter()
            .find(|arc| arc.node as usize == a)
            .map(|arc| arc.edge as usize)
    }

    /// The graph index of the edge in `slot`.
    pub(crate) fn graph_edge(&self, slot: usize) -> usize {
        self.edge_ids[slot] as usize
    }

    /// The in-edges of the node at search position `v`.
    pub(crate) fn inc(&self, v: usize) -> &[Arc] {
        &self.inc[self.in_start[v]..self.in_start[v + 1]]
    }
}

impl<S: AsImageState + Clone> Roadmap<S> {
    /// Builds the roadmap: each node joined to the `k` nearest found by
    /// `knn`, weighted by `metric` (the paper's Algorithm 1, no collision
    /// checks).
    ///
    /// # Errors
    /// [`PrmError::Build`] for no nodes, `k = 0` or mixed keypoint counts;
    /// [`PrmError::Metric`] / [`PrmError::BadDistance`] when the metric fails.
    pub fn build(
        nodes: Vec<S>,
        metric: &dyn Metric<S>,
        knn: &dyn KNearest<S>,
        cfg: BuildConfig,
    ) -> Result<Self, PrmError> {
        let _span = tracing::info_span!(
            "roadmap_build",
            metric = metric.name(),
            nodes = nodes.len(),
            k = cfg.k
        )
        .entered();
        let n_keypoints = check_build(&nodes, cfg)?;
        let (mut neighbours, scored) = {
            let _span = tracing::debug_span!("k_nearest").entered();
            knn.k_nearest_scored(&nodes, cfg.k)?
        };
        if neighbours.len() != nodes.len() {
            return Err(PrmError::Build(format!(
                "neighbour search returned {} lists for {} nodes",
                neighbours.len(),
                nodes.len()
            )));
        }
        if cfg.image_neighbours > 0 {
            let _span = tracing::debug_span!("image_neighbours").entered();
            add_image_neighbours(
                &nodes,
                &mut neighbours,
                &scored,
                metric,
                cfg.image_neighbours,
            )?;
        }
        let directed = !metric.is_symmetric();
        let mut edges = Edges::new(nodes.len(), cfg.k, metric.name());
        for (i, list) in neighbours.iter().enumerate() {
            for &(j, d) in list {
                if j >= nodes.len() || j == i {
                    return Err(PrmError::Build(format!(
                        "neighbour search returned node {j} for node {i}"
                    )));
                }
                edges.add(i, j, d)?;
                if !directed {
                    edges.add(j, i, d)?;
                }
            }
        }
        if directed && cfg.bidirectional {
            let _span = tracing::debug_span!("reverse_edges").entered();
            edges.add_reverses(&nodes, &neighbours, &scored, metric)?;
        }
        let mut rm = Self {
            nodes,
            adjacency: std::sync::OnceLock::new(),
            components: std::sync::OnceLock::new(),
            search: std::sync::OnceLock::new(),
            image_index: std::sync::OnceLock::new(),
            graph: edges.graph,
            metric: metric.name().to_owned(),
            directed,
            k: cfg.k,
            n_keypoints,
            info: crate::RoadmapInfo::default(),
            insertion_candidates: None,
            repair_factor: crate::query::DEFAULT_REPAIR_FACTOR,
            landmarks: None,
        };
        {
            let _span = tracing::debug_span!("landmarks", count = cfg.landmarks).entered();
            rm.set_landmarks(cfg.landmarks);
        }
        // The searches' copy now, while the rows are fresh, and the image
        // index of state endpoints' joins: a built roadmap's first query
        // pays nothing extra (a loaded one's does).
        let _span = tracing::debug_span!("query_views").entered();
        rm.search_view();
        rm.image_index();
        Ok(rm)
    }
}

/// Adds to each node's neighbour list its `k` nearest in image space that
/// the list lacks, weighted by `metric`: from the search's own scores where
/// it kept them, the rest in one batched call.
fn add_image_neighbours<S: AsImageState>(
    nodes: &[S],
    neighbours: &mut [Vec<(usize, f64)>],
    scored: &[Vec<(usize, f64)>],
    metric: &dyn Metric<S>,
    k: usize,
) -> Result<(), PrmError> {
    let dim = nodes[0].image_state().as_flat().len();
    let flat: Vec<f64> = nodes
        .iter()
        .flat_map(|n| n.image_state().as_flat().iter().copied())
        .collect();
    let tree = kspace_types::KdTree::new(flat, dim);
    let k = k.min(nodes.len() - 1);
    let nearest = |i: usize| tree.nearest(tree.row(i), k, Some(i));
    // Two halves at once where a second thread can be had (the lists do
    // not depend on it).
    let (n, half) = (nodes.len(), nodes.len() / 2);
    let by_image: Vec<Vec<(usize, f64)>> = std::thread::scope(|s| {
        let other = std::thread::Builder::new()
            .spawn_scoped(s, || (half..n).map(nearest).collect::<Vec<_>>());
        let mut lists: Vec<_> = (0..half).map(nearest).collect();
        match other.map(|h| h.join()) {
            Ok(Ok(rest)) => lists.extend(rest),
            _ => lists.extend((half..n).map(nearest)),
        }
        lists
    });
    // (from, to, score if the search kept one)
    let mut wanted: Vec<(usize, usize, Option<f64>)> = Vec::new();
    for ((i, list), near) in neighbours.iter().enumerate().zip(by_image) {
        for (j, _) in near {
            if list.iter().any(|p| p.0 == j) {
                continue;
            }
            let known = scored.get(i).and_then(|row| {
                row.binary_search_by_key(&j, |p| p.0)
                    .ok()
                    .map(|at| row[at].1)
            });
            wanted.push((i, j, known));
        }
    }
    let pairs: Vec<(usize, usize)> = wanted.iter().map(|w| (w.0, w.1)).collect();
    let known: Vec<Option<f64>> = wanted.iter().map(|w| w.2).collect();
    let d = distances_filled(nodes, metric, &pairs, &known)?;
    for ((i, j), d) in pairs.into_iter().zip(d) {
        neighbours[i].push((j, d));
    }
    Ok(())
}

/// The distance of each pair: `known`'s where it has one, the rest from
/// `metric` in one batched call.
///
/// # Errors
/// The metric's, and a metric that returns another count of distances.
fn distances_filled<S>(
    nodes: &[S],
    metric: &dyn Metric<S>,
    pairs: &[(usize, usize)],
    known: &[Option<f64>],
) -> Result<Vec<f64>, PrmError> {
    let unknown: Vec<(usize, usize)> = pairs
        .iter()
        .zip(known)
        .filter(|(_, k)| k.is_none())
        .map(|(&p, _)| p)
        .collect();
    let d = metric.distances_of_pairs(nodes, &unknown)?;
    if d.len() != unknown.len() {
        return Err(PrmError::Build(format!(
            "the metric returned {} distances for {} pairs",
            d.len(),
            unknown.len()
        )));
    }
    let mut asked = d.into_iter();
    Ok(known
        .iter()
        .map(|k| k.or_else(|| asked.next()).unwrap_or(f64::NAN))
        .collect())
}

/// Refuses what cannot be built (no nodes, a `k` the nodes cannot give,
/// too many landmarks, mixed keypoint counts, more memory than the machine
/// has); gives the nodes' keypoint count.
fn check_build<S: AsImageState>(nodes: &[S], cfg: BuildConfig) -> Result<usize, PrmError> {
    if nodes.is_empty() {
        return Err(PrmError::Build("no nodes".into()));
    }
    if cfg.k == 0 {
        return Err(PrmError::Build("k must be at least 1".into()));
    }
    if cfg.k >= nodes.len() {
        return Err(PrmError::Build(format!(
            "k = {} needs more than {} nodes: each node's k neighbours are other nodes",
            cfg.k,
            nodes.len()
        )));
    }
    if cfg.landmarks > MAX_LANDMARKS {
        return Err(PrmError::Build(format!(
            "{} landmarks is over the limit of {MAX_LANDMARKS}",
            cfg.landmarks
        )));
    }
    let n_keypoints = nodes[0].image_state().n_keypoints();
    if let Some(i) = nodes
        .iter()
        .position(|s| s.image_state().n_keypoints() != n_keypoints)
    {
        return Err(PrmError::Build(format!(
            "node {i} has {} keypoints, node 0 has {n_keypoints}",
            nodes[i].image_state().n_keypoints()
        )));
    }
    let need = estimated_build_bytes(nodes.len(), n_keypoints, cfg.k, cfg.landmarks);
    if let Some(have) = available_memory_bytes()
        && need > have
    {
        return Err(PrmError::Build(format!(
            "{} nodes with k = {} need about {:.1} GB to build, and this machine has {:.1} GB available: use fewer nodes (subsample the dataset) or a smaller k",
            nodes.len(),
            cfg.k,
            need as f64 / 1e9,
            have as f64 / 1e9
        )));
    }
    Ok(n_keypoints)
}

/// The graph a build adds its edges to, each directed edge once.
struct Edges<'m> {
    graph: DiGraph<(), f64, u32>,
    present: HashSet<(u32, u32)>,
    metric: &'m str,
}

impl<'m> Edges<'m> {
    fn new(n_nodes: usize, k: usize, metric: &'m str) -> Self {
        let mut graph = DiGraph::<(), f64, u32>::with_capacity(n_nodes, n_nodes * k * 2);
        for _ in 0..n_nodes {
            graph.add_node(());
        }
        Self {
            graph,
            present: HashSet::with_capacity(n_nodes * k * 2),
            metric,
        }
    }

    /// Adds the edge `from -> to` of weight `value` unless it is there.
    ///
    /// # Errors
    /// [`PrmError::BadDistance`] for a weight that is not a finite
    /// distance.
    fn add(&mut self, from: usize, to: usize, value: f64) -> Result<(), PrmError> {
        if !(value.is_finite() && value >= 0.0) {
            return Err(PrmError::BadDistance {
                metric: self.metric.to_owned(),
                value,
                from,
                to,
            });
        }
        if self.present.insert((from as u32, to as u32)) {
            self.graph
                .add_edge(NodeIndex::new(from), NodeIndex::new(to), value);
        }
        Ok(())
    }

    /// Adds every neighbour edge's reverse that is missing, weighted by the
    /// (asymmetric) metric: those the neighbour search already scored,
    /// then the rest in one batched call.
    fn add_reverses<S>(
        &mut self,
        nodes: &[S],
        neighbours: &[Vec<(usize, f64)>],
        scored: &[Vec<(usize, f64)>],
        metric: &dyn Metric<S>,
    ) -> Result<(), PrmError> {
        let mut wanted: Vec<(usize, usize)> = Vec::new();
        for (i, list) in neighbours.iter().enumerate() {
            for &(j, _) in list {
                if !self.present.contains(&(j as u32, i as u32)) {
                    wanted.push((j, i));
                }
            }
        }
        wanted.sort_unstable();
        wanted.dedup();
        let known: Vec<Option<f64>> = wanted
            .iter()
            .map(|&(j, i)| {
                let row = scored.get(j)?;
                let at = row.binary_search_by_key(&i, |p| p.0).ok()?;
                Some(row[at].1)
            })
            .collect();
        let d = distances_filled(nodes, metric, &wanted, &known)?;
        for (&(j, i), d) in wanted.iter().zip(d) {
            self.add(j, i, d)?;
        }
        Ok(())
    }
}

impl<S> Roadmap<S> {
    /// The node states.
    pub fn nodes(&self) -> &[S] {
        &self.nodes
    }

    /// Number of nodes.
    pub fn n_nodes(&self) -> usize {
        self.nodes.len()
    }

    /// Name of the metric it was built with.
    pub fn metric_name(&self) -> &str {
        &self.metric
    }

    /// Whether the roadmap is directed (asymmetric metric).
    pub fn is_directed(&self) -> bool {
        self.directed
    }

    /// Neighbours per node it was built with.
    pub fn k(&self) -> usize {
        self.k
    }

    /// Keypoints per node.
    pub fn n_keypoints(&self) -> usize {
        self.n_keypoints
    }

    /// Provenance (dataset and model checksums).
    pub fn info(&self) -> &crate::RoadmapInfo {
        &self.info
    }

    /// Sets the provenance.
    pub fn set_info(&mut self, info: crate::RoadmapInfo) {
        self.info = info;
    }

    /// Limits the metric evaluations that join an arbitrary start or goal
    /// state: only the `n` nodes nearest in image space are candidates for
    /// its k neighbours (`None`, the default: every node). Worth it for an
    /// expensive metric such as the learned one, whose neighbours lie among
    /// the image-space nearest.
    pub fn set_insertion_candidates(&mut self, n: Option<usize>) {
        self.insertion_candidates = n;
    }

    /// How much a query's repair of its search after an edge fails may
    /// cost before the query drops it and searches again from scratch: a
    /// repair (LPA*) may take `factor` times the heap entries of the
    /// query's last search from scratch (at least `factor` times 4,096).
    /// The default, 1, keeps the repairs that pay (most: an edge that
    /// fails near the goal leaves little to redo) and drops the ones that
    /// do not (an edge near the start can leave most of the search to
    /// redo, vertex by vertex, at several times the cost of searching
    /// again). 0: every search from scratch (repeated A*); `usize::MAX`:
    /// every repair kept. The paths' costs do not depend on it.
    pub fn set_repair_factor(&mut self, factor: usize) {
        self.repair_factor = factor;
    }

    /// Chooses `count` landmarks (at most one a node; 0 removes them) and
    /// computes their roadmap distances, which give every later query an
    /// admissible A* heuristic whatever the metric: the lower bounds of
    /// ALT (A*, landmarks, triangle inequality). Costs two Dijkstra
    /// searches a landmark (one for an undirected roadmap) and
    /// `2 * count` numbers a node.
    pub fn set_landmarks(&mut self, count: usize) {
        self.search = std::sync::OnceLock::new();
        self.landmarks = (count > 0)
            .then(|| crate::landmarks::Landmarks::compute(self.adjacency(), self.directed, count));
    }

    /// Landmarks of the A* lower bounds.
    pub fn n_landmarks(&self) -> usize {
        self.landmarks.as_ref().map_or(0, |l| l.len())
    }

    /// Number of directed edges.
    pub fn n_directed_edges(&self) -> usize {
        self.graph.edge_count()
    }

    /// Every directed edge as `(from, to, weight)`, in insertion order.
    pub fn edges(&self) -> impl Iterator<Item = (usize, usize, f64)> + '_ {
        self.graph
            .edge_references()
            .map(|e| (e.source().index(), e.target().index(), *e.weight()))
    }

    /// The out-edges of `node` as `(to, weight)`.
    ///
    /// # Panics
    /// When `node` is out of range.
    pub fn out_edges(&self, node: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let rows = self.adjacency();
        rows.out(rows.rank(node))
            .iter()
            .map(|a| (rows.id(a.node as usize), a.weight))
    }

    /// The compressed edge rows, built on first use (about 0.6 s at
    /// 295,000 nodes).
    pub(crate) fn adjacency(&self) -> &Adjacency {
        self.adjacency.get_or_init(|| Adjacency::of(&self.graph))
    }

    /// The components, by search position.
    pub(crate) fn components(&self) -> &Components {
        self.components
            .get_or_init(|| Components::of(self.adjacency(), self.nodes.len(), self.directed))
    }

    /// Node, edge, degree, component and weight counts.
    pub fn stats(&self) -> RoadmapStats {
        let weights: Vec<f64> = self.graph.edge_weights().copied().collect();
        let (mut lo, mut hi, mut sum) = (f64::INFINITY, f64::NEG_INFINITY, 0.0);
        for &w in &weights {
            lo = lo.min(w);
            hi = hi.max(w);
            sum += w;
        }
        let mean = if weights.is_empty() {
            0.0
        } else {
            sum / weights.len() as f64
        };
        RoadmapStats {
            n_nodes: self.nodes.len(),
            n_directed_edges: weights.len(),
            mean_out_degree: weights.len() as f64 / self.nodes.len().max(1) as f64,
            n_components: petgraph::algo::connected_components(&self.graph),
            n_landmarks: self.n_landmarks(),
            weight_min_mean_max: if weights.is_empty() {
                [0.0; 3]
            } else {
                [lo, mean, hi]
            },
        }
    }
}

impl<S: Clone> Roadmap<S> {
    /// The states and landmark values in search order, built on first use
    /// (a copy of the states: about 60 MB at 295,000 nodes).
    pub(crate) fn search_view(&self) -> &SearchView<S> {
        self.search.get_or_init(|| {
            let rows = self.adjacency();
            SearchView {
                states: (0..self.nodes.len())
                    .map(|v| self.nodes[rows.id(v)].clone())
                    .collect(),
                landmarks: self.landmarks.as_ref().map(|l| l.in_search_order(rows)),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use petgraph::graph::EdgeIndex;

    /// The compressed rows hold exactly petgraph's edges under the search
    /// order's numbering, each row sorted by search position, a node's
    /// out-edges in one run of slots; the order is breadth first; and each
    /// edge's reverse is the one `find_edge` finds.
    #[test]
    fn adjacency_rows_hold_the_graph_in_search_order() {
        let n = 40;
        let mut graph = DiGraph::<(), f64, u32>::with_capacity(n, 0);
        for _ in 0..n {
            graph.add_node(());
        }
        let mut x: u64 = 12345;
        let mut next = || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (x >> 33) as usize
        };
        for i in 0..400 {
            let (a, b) = (next() % n, next() % n);
            if a != b
                && graph
                    .find_edge(NodeIndex::new(a), NodeIndex::new(b))
                    .is_none()
            {
                graph.add_edge(NodeIndex::new(a), NodeIndex::new(b), i as f64);
            }
        }
        let adj = Adjacency::of(&graph);
        let mut seen: Vec<usize> = (0..n).map(|v| adj.id(v)).collect();
        seen.sort_unstable();
        assert_eq!(seen, (0..n).collect::<Vec<_>>(), "a permutation");
        // Breadth first: a node reached from an earlier one comes in the
        // order of its first parent; one that is not (a new root) comes
        // after every node the earlier ones reach.
        let mut last_parent = 0;
        for v in 0..n {
            assert_eq!(adj.rank(adj.id(v)), v);
            match adj
                .inc(v)
                .iter()
                .map(|a| a.node as usize)
                .filter(|&u| u < v)
                .min()
            {
                Some(parent) => {
                    assert!(
                        parent >= last_parent,
                        "position {v}: parent {parent} after {last_parent}"
                    );
                    last_parent = parent;
                }
                None => {
                    assert!(
                        (0..v).all(|u| adj.out(u).iter().all(|a| (a.node as usize) < v)),
                        "root {v} while earlier nodes reach beyond it"
                    );
                    last_parent = v;
                }
            }
        }
        let graph_arcs = |arcs: &[Arc]| -> Vec<(u32, u32, f64)> {
            arcs.iter()
                .map(|a| {
                    (
                        adj.id(a.node as usize) as u32,
                        adj.graph_edge(a.edge as usize) as u32,
                        a.weight,
                    )
                })
                .collect()
        };
        for v in graph.node_indices() {
            let r = adj.rank(v.index());
            let by_rank = |mut arcs: Vec<(u32, u32, f64)>| {
                arcs.sort_by_key(|a| adj.rank(a.0 as usize));
                arcs
            };
            let want = by_rank(
                graph
                    .edges(v)
                    .map(|e| {
                        (
                            e.target().index() as u32,
                            e.id().index() as u32,
                            *e.weight(),
                        )
                    })
                    .collect(),
            );
            assert_eq!(graph_arcs(adj.out(r)), want, "out-edges of {v:?}");
            let mut slots: Vec<usize> = adj.out(r).iter().map(|a| a.edge as usize).collect();
            slots.sort_unstable();
            assert_eq!(
                slots,
                (adj.out_start[r]..adj.out_start[r + 1]).collect::<Vec<_>>()
            );
            let want = by_rank(
                graph
                    .edges_directed(v, petgraph::Direction::Incoming)
                    .map(|e| {
                        (
                            e.source().index() as u32,
                            e.id().index() as u32,
                            *e.weight(),
                        )
                    })
                    .collect(),
            );
            assert_eq!(graph_arcs(adj.inc(r)), want, "in-edges of {v:?}");
        }
        let mut reversed = 0;
        for e in graph.edge_indices() {
            let (a, b) = graph.edge_endpoints(e).expect("an edge");
            let reverse = adj
                .edge(adj.rank(b.index()), adj.rank(a.index()))
                .map(|slot| EdgeIndex::new(adj.graph_edge(slot)));
            assert_eq!(reverse, graph.find_edge(b, a), "reverse of {e:?}");
            reversed += usize::from(reverse.is_some());
        }
        assert!(reversed > 0, "the graph has two-way edges to test");
    }

    /// Components tell reachability both ways on a symmetric graph, only
    /// "unreachable" on an asymmetric one.
    #[test]
    fn components_decide_reachability_only_when_symmetric() {
        let graph = |edges: &[(u32, u32)]| {
            let mut g = DiGraph::<(), f64, u32>::with_capacity(5, 0);
            for _ in 0..5 {
                g.add_node(());
            }
            for &(a, b) in edges {
                g.add_edge(NodeIndex::new(a as usize), NodeIndex::new(b as usize), 1.0);
            }
            g
        };
        // Components are by search position: node ids in and out.
        let components = |g: &DiGraph<(), f64, u32>, directed: bool| {
            let rows = Adjacency::of(g);
            let c = Components::of(&rows, 5, directed);
            move |from: &[usize], to: &[usize]| {
                c.reach(
                    from.iter().map(|&v| rows.rank(v)),
                    to.iter().map(|&v| rows.rank(v)),
                )
            }
        };
        // 0 - 1 - 2 and 3 - 4, every edge both ways.
        let both = graph(&[(0, 1), (1, 0), (1, 2), (2, 1), (3, 4), (4, 3)]);
        for directed in [false, true] {
            let reach = components(&both, directed);
            assert_eq!(reach(&[0], &[2]), Some(true));
            assert_eq!(reach(&[2], &[0]), Some(true));
            assert_eq!(reach(&[0, 1], &[4]), Some(false));
            assert_eq!(reach(&[0, 3], &[4]), Some(true));
        }
        // 0 -> 1 -> 2 only: 2 does not reach 0, though they share a component.
        let one_way = graph(&[(0, 1), (1, 2), (3, 4), (4, 3)]);
        let reach = components(&one_way, true);
        assert_eq!(reach(&[2], &[0]), None);
        assert_eq!(reach(&[0], &[3]), Some(false));
        assert_eq!(reach(&[3], &[4]), None, "asymmetric somewhere: no shortcut");
        // Node 1 has both directions with 0 and an in-edge from 2 alone:
        // its out-neighbours are among its in-neighbours, node 2's are not.
        let in_only = graph(&[(0, 1), (1, 0), (2, 1), (3, 4), (4, 3)]);
        let reach = components(&in_only, true);
        assert_eq!(reach(&[1], &[2]), None);
        assert_eq!(reach(&[0], &[1]), None);
    }
}
