//! k-nearest-neighbour search: exact for any metric, exact and fast for
//! image states, and approximate through HNSW.

use hnsw_rs::prelude::{DistL2, Hnsw};
use kspace_types::{
    AsImageState, HasJoints, KNearest, KdTree, Metric, MetricError, TopK, select_k_smallest,
    squared_distance, squared_distance_exceeds,
};

use crate::ImageMetricError;

/// Exact k-nearest under any metric: `n` batched calls of
/// [`Metric::distances_from`]. O(n^2) distance evaluations.
#[derive(Debug, Clone, Copy)]
pub struct ExactKnn<M>(pub M);

impl<S, M: Metric<S>> KNearest<S> for ExactKnn<M> {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        nodes
            .iter()
            .enumerate()
            .map(|(i, node)| {
                let mut top = TopK::new(k);
                for (j, d) in self.0.distances_from(node, nodes)?.into_iter().enumerate() {
                    if j != i {
                        top.push(j, d);
                    }
                }
                Ok(top.into_sorted())
            })
            .collect()
    }
}

fn flat_states<S: AsImageState>(nodes: &[S]) -> Result<(Vec<f64>, usize), MetricError> {
    let dim = nodes.first().map_or(0, |n| n.image_state().as_flat().len());
    let mut flat = Vec::with_capacity(dim * nodes.len());
    for n in nodes {
        let s = n.image_state().as_flat();
        if s.len() != dim {
            return Err(MetricError::new(
                "image",
                ImageMetricError::KeypointCountMismatch {
                    from: dim / 2,
                    to: s.len() / 2,
                },
            ));
        }
        flat.extend_from_slice(s);
    }
    Ok((flat, dim))
}

/// Exact Euclidean k-nearest over the rows of a flat `n x dim` matrix
/// (row-major): for each row, up to `k` `(row, distance)` pairs, ascending,
/// ties by index.
///
/// Below [`KD_TREE_FROM`] rows they are sorted by their projection on the
/// data's principal axis; since `|proj(a) - proj(b)| <= ||a - b||`, the
/// scan outward from each row stops as soon as the projection gap exceeds
/// the k-th distance found. From it on, a k-d tree. Either answer is the
/// brute-force one, typically for a small fraction of its distance
/// evaluations.
pub fn exact_knn_flat(flat: &[f64], dim: usize, k: usize) -> Vec<Vec<(usize, f64)>> {
    let n = flat.len().checked_div(dim).unwrap_or(0);
    if n >= KD_TREE_FROM {
        return kd_knn(flat, dim, k);
    }
    projection_knn(flat, dim, k)
}

/// From this many rows on, [`exact_knn_flat`] searches a k-d tree: the
/// projection scan's window grows with the data (29,500 nodes: 1.2 s,
/// 88,600: 6.8 s, 295,000: 60 s on 2 cores). The two are about even at 500
/// rows of the default dataset; at its 2,954 the tree took 10-20 against
/// 29-37 ms for the 48 nearest in 3 joint-like coordinates (the learned
/// fast search's embedding) and 18-23 against 25-28 ms for the 25 nearest
/// image states (2026-12-15, both in one process, alternating).
const KD_TREE_FROM: usize = 1_000;

/// Splits the rows among the cores, in order, so the answer is the same
/// however many there are.
fn per_row<F>(n: usize, search: F) -> Vec<Vec<(usize, f64)>>
where
    F: Fn(usize) -> Vec<(usize, f64)> + Sync,
{
    let threads = std::thread::available_parallelism()
        .map_or(1, std::num::NonZero::get)
        .min(8)
        .min(n / 2_000 + 1);
    if threads <= 1 {
        return (0..n).map(search).collect();
    }
    let chunk = n.div_ceil(threads);
    std::thread::scope(|scope| {
        let handles: Vec<_> = (0..threads)
            .map(|t| {
                let search = &search;
                scope.spawn(move || {
                    (t * chunk..((t + 1) * chunk).min(n))
                        .map(search)
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("a k-nearest worker does not panic"))
            .collect()
    })
}

/// Exact k-nearest through a [`KdTree`] (pruning is strict, so ties
/// break by index as in brute force).
fn kd_knn(flat: &[f64], dim: usize, k: usize) -> Vec<Vec<(usize, f64)>> {
    // Called from 1,000 rows on, so `dim > 0`.
    let n = flat.len() / dim;
    let tree = KdTree::new(flat[..n * dim].to_vec(), dim);
    per_row(tree.len(), |i| tree.nearest(tree.row(i), k, Some(i)))
}

/// The projection scan of [`exact_knn_flat`], for smaller sets.
fn projection_knn(flat: &[f64], dim: usize, k: usize) -> Vec<Vec<(usize, f64)>> {
    let n = flat.len().checked_div(dim).unwrap_or(0);
    let row = |i: usize| &flat[i * dim..(i + 1) * dim];
    let axis = principal_axis(flat, n, dim);
    let proj: Vec<f64> = (0..n)
        .map(|i| row(i).iter().zip(&axis).map(|(x, a)| x * a).sum())
        .collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| proj[a].total_cmp(&proj[b]).then(a.cmp(&b)));
    let mut pos = vec![0usize; n];
    for (p, &i) in order.iter().enumerate() {
        pos[i] = p;
    }
    // Rounding in the projections: widen the bound by a relative slack.
    let scale = proj.iter().fold(0.0f64, |m, p| m.max(p.abs())).max(1.0);
    let slack = 1e-9 * scale;
    let search = |i: usize| {
        let a = row(i);
        let p = pos[i];
        let mut top = TopK::new(k);
        let (mut lo, mut hi) = (p, p + 1);
        loop {
            let gap_lo = (lo > 0).then(|| proj[i] - proj[order[lo - 1]]);
            let gap_hi = (hi < n).then(|| proj[order[hi]] - proj[i]);
            let (j, gap) = match (gap_lo, gap_hi) {
                (Some(l), Some(h)) if l <= h => {
                    lo -= 1;
                    (order[lo], l)
                }
                (_, Some(h)) => {
                    hi += 1;
                    (order[hi - 1], h)
                }
                (Some(l), None) => {
                    lo -= 1;
                    (order[lo], l)
                }
                (None, None) => break,
            };
            let threshold = top.threshold();
            if gap - slack > threshold {
                break;
            }
            // Stop summing once past the k-th distance (with a margin for
            // rounding: such a row would be refused anyway). Select on the
            // roots, exactly as the generic search does, so ties break the
            // same way.
            let limit = threshold * threshold * (1.0 + 1e-12);
            if !squared_distance_exceeds(a, row(j), limit) {
                top.push(j, squared_distance(a, row(j)).sqrt());
            }
        }
        top.into_sorted()
    };
    per_row(n, search)
}

/// The unit direction of largest variance (power iteration on the
/// covariance, from a fixed start: deterministic).
fn principal_axis(flat: &[f64], n: usize, dim: usize) -> Vec<f64> {
    if n == 0 || dim == 0 {
        return vec![1.0; dim];
    }
    let mut mean = vec![0.0; dim];
    for r in flat.chunks_exact(dim) {
        mean.iter_mut().zip(r).for_each(|(m, x)| *m += x / n as f64);
    }
    let mut cov = vec![0.0; dim * dim];
    for r in flat.chunks_exact(dim) {
        for a in 0..dim {
            let da = r[a] - mean[a];
            for b in 0..dim {
                cov[a * dim + b] += da * (r[b] - mean[b]);
            }
        }
    }
    let mut v = vec![1.0 / (dim as f64).sqrt(); dim];
    for _ in 0..50 {
        let w: Vec<f64> = (0..dim)
            .map(|a| (0..dim).map(|b| cov[a * dim + b] * v[b]).sum())
            .collect();
        let norm = w.iter().map(|x| x * x).sum::<f64>().sqrt();
        if norm == 0.0 || !norm.is_finite() {
            break;
        }
        v = w.into_iter().map(|x| x / norm).collect();
    }
    v
}

/// Exact k-nearest under the image metric on a flat coordinate matrix:
/// the same answer as `ExactKnn(ImageMetric)`, much faster (see
/// `docs/benchmarks.md`).
#[derive(Debug, Clone, Copy, Default)]
pub struct ImageExactKnn;

impl<S: AsImageState> KNearest<S> for ImageExactKnn {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        let (flat, dim) = flat_states(nodes)?;
        Ok(exact_knn_flat(&flat, dim, k))
    }
}

/// Exact k-nearest under the joint metric (benchmark only), on a flat
/// matrix of the recorded joint angles: the same answer as
/// `ExactKnn(JointMetric)`, faster.
#[derive(Debug, Clone, Copy, Default)]
pub struct JointExactKnn;

impl<S: HasJoints> KNearest<S> for JointExactKnn {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        let err = |e| MetricError::new("joint", e);
        let dim = match nodes.first() {
            Some(n) => n
                .joints_rad()
                .ok_or_else(|| err(ImageMetricError::NoJoints))?
                .len(),
            None => return Ok(Vec::new()),
        };
        let mut flat = Vec::with_capacity(dim * nodes.len());
        for n in nodes {
            let q = n
                .joints_rad()
                .ok_or_else(|| err(ImageMetricError::NoJoints))?;
            if q.len() != dim {
                return Err(err(ImageMetricError::JointCountMismatch {
                    from: dim,
                    to: q.len(),
                }));
            }
            flat.extend_from_slice(q.as_slice());
        }
        Ok(exact_knn_flat(&flat, dim, k))
    }
}

/// Approximate k-nearest under the image metric through an HNSW index
/// (`hnsw_rs`, inserted serially, so the result is deterministic). The
/// neighbour sets are approximate; their distances are exact (recomputed in
/// f64).
#[derive(Debug, Clone, Copy)]
pub struct HnswKnn {
    /// Links per node and layer (`hnsw_rs` accepts at most 256).
    pub max_nb_connection: usize,
    /// Candidate list size while building.
    pub ef_construction: usize,
    /// Candidate list size while searching (at least k + 1 is used).
    pub ef_search: usize,
}

impl Default for HnswKnn {
    fn default() -> Self {
        Self {
            max_nb_connection: 32,
            ef_construction: 200,
            ef_search: 128,
        }
    }
}

impl<S: AsImageState> KNearest<S> for HnswKnn {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        // hnsw_rs exits the process on some bad parameters: check first.
        if self.max_nb_connection == 0 || self.max_nb_connection > 256 || self.ef_construction == 0
        {
            return Err(MetricError::new(
                "image",
                ImageMetricError::InvalidHnsw(format!(
                    "max_nb_connection {} must be in 1..=256 and ef_construction {} positive",
                    self.max_nb_connection, self.ef_construction
                )),
            ));
        }
        let (flat, dim) = flat_states(nodes)?;
        let n = nodes.len();
        if n == 0 {
            return Ok(Vec::new());
        }
        let data: Vec<Vec<f32>> = flat
            .chunks_exact(dim)
            .map(|c| c.iter().map(|&v| v as f32).collect())
            .collect();
        let max_layer = 16;
        let index = Hnsw::<f32, DistL2>::new(
            self.max_nb_connection,
            n,
            max_layer,
            self.ef_construction,
            DistL2 {},
        );
        for (i, v) in data.iter().enumerate() {
            index.insert_slice((v.as_slice(), i));
        }
        let ef = self.ef_search.max(k + 1);
        let mut out = Vec::with_capacity(n);
        for (i, v) in data.iter().enumerate() {
            let found = index.search(v, k + 1, ef);
            let a = &flat[i * dim..(i + 1) * dim];
            let candidates = found
                .into_iter()
                .map(|nb| nb.d_id)
                .filter(|&j| j != i)
                .map(|j| (j, squared_distance(a, &flat[j * dim..(j + 1) * dim]).sqrt()))
                .collect();
            out.push(select_k_smallest(candidates, k));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ImageMetric;
    use kspace_types::ImageState;

    #[test]
    fn kd_tree_equals_projection_scan_ties_and_duplicates_included() {
        // A 3-parameter family embedded in 12 coordinates, on a lattice
        // (many equal distances), with exact duplicates.
        let mut flat = Vec::new();
        for i in 0..3_000u32 {
            let (a, b, c) = (
                f64::from(i % 17),
                f64::from((i / 17) % 13),
                f64::from(i / 221),
            );
            let i = f64::from(i % 500);
            let dup = if i < 40.0 { 0.0 } else { i * 1e-3 };
            for w in 0..4 {
                let w = f64::from(w);
                flat.extend([a * (1.0 + w), b - w * a, c * 2.0 + dup]);
            }
        }
        for k in [1, 7, 25] {
            let kd = kd_knn(&flat, 12, k);
            let scan = projection_knn(&flat, 12, k);
            assert_eq!(kd, scan, "k = {k}");
        }
    }

    fn grid(n: usize) -> Vec<ImageState> {
        (0..n)
            .map(|i| {
                let (x, y) = (
                    (i % 13) as f64 * 7.0,
                    (i / 13) as f64 * 5.0 + (i % 3) as f64 * 0.3,
                );
                ImageState::new(&[[x, y], [x + 1.0, y * 0.5], [2.0 * x, y]]).expect("valid")
            })
            .collect()
    }

    #[test]
    fn fast_exact_equals_generic_exact() {
        let nodes = grid(150);
        let a = ImageExactKnn.k_nearest(&nodes, 10).expect("ok");
        let b = ExactKnn(ImageMetric).k_nearest(&nodes, 10).expect("ok");
        for (x, y) in a.iter().zip(&b) {
            let ix: Vec<usize> = x.iter().map(|p| p.0).collect();
            let iy: Vec<usize> = y.iter().map(|p| p.0).collect();
            assert_eq!(ix, iy);
            for (p, q) in x.iter().zip(y) {
                assert!((p.1 - q.1).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn fast_joint_exact_equals_generic_exact() {
        use crate::JointMetric;
        use kspace_types::{JointVector, Sample};
        let nodes: Vec<Sample> = grid(200)
            .into_iter()
            .enumerate()
            .map(|(i, image)| Sample {
                image,
                joints_rad: Some(
                    JointVector::new(vec![
                        (i % 7) as f64 * 0.3,
                        (i % 11) as f64 * 0.2,
                        (i / 17) as f64 * 0.1,
                    ])
                    .expect("finite"),
                ),
            })
            .collect();
        let a = JointExactKnn.k_nearest(&nodes, 12).expect("ok");
        let b = ExactKnn(JointMetric).k_nearest(&nodes, 12).expect("ok");
        assert_eq!(a, b);
    }

    #[test]
    fn neighbours_exclude_self_and_are_sorted() {
        let nodes = grid(60);
        for (i, list) in ImageExactKnn
            .k_nearest(&nodes, 5)
            .expect("ok")
            .iter()
            .enumerate()
        {
            assert_eq!(list.len(), 5);
            assert!(list.iter().all(|p| p.0 != i));
            assert!(list.windows(2).all(|w| w[0].1 <= w[1].1));
        }
    }

    #[test]
    fn hnsw_rejects_bad_parameters_instead_of_exiting() {
        let knn = HnswKnn {
            max_nb_connection: 300,
            ..HnswKnn::default()
        };
        assert!(knn.k_nearest(&grid(10), 3).is_err());
    }

    #[test]
    fn mixed_keypoint_counts_are_an_error() {
        let mut nodes = grid(5);
        nodes.push(ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).expect("valid"));
        assert!(ImageExactKnn.k_nearest(&nodes, 2).is_err());
        assert!(HnswKnn::default().k_nearest(&nodes, 2).is_err());
    }
}
