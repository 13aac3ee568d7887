//! k-nearest-neighbour search: exact for any metric, exact and fast for
//! image states, and approximate through HNSW.

use hnsw_rs::prelude::{DistL2, Hnsw};
use kspace_types::{AsImageState, KNearest, Metric, MetricError, select_k_smallest};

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
                let d = self.0.distances_from(node, nodes)?;
                let candidates = d.into_iter().enumerate().filter(|&(j, _)| j != i).collect();
                Ok(select_k_smallest(candidates, k))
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

/// Exact k-nearest under the image metric on a flat coordinate matrix:
/// the same answer as `ExactKnn(ImageMetric)`, several times faster.
#[derive(Debug, Clone, Copy, Default)]
pub struct ImageExactKnn;

impl<S: AsImageState> KNearest<S> for ImageExactKnn {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        let (flat, dim) = flat_states(nodes)?;
        let n = nodes.len();
        let mut out = Vec::with_capacity(n);
        let mut d = vec![0.0f64; n];
        for i in 0..n {
            let a = &flat[i * dim..(i + 1) * dim];
            for (j, b) in flat.chunks_exact(dim).enumerate() {
                d[j] = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt();
            }
            let candidates = d.iter().enumerate().filter(|&(j, _)| j != i).map(|(j, &v)| (j, v)).collect();
            out.push(select_k_smallest(candidates, k));
        }
        Ok(out)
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
        if self.max_nb_connection == 0 || self.max_nb_connection > 256 || self.ef_construction == 0 {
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
        let data: Vec<Vec<f32>> = flat.chunks_exact(dim).map(|c| c.iter().map(|&v| v as f32).collect()).collect();
        let max_layer = 16;
        let index = Hnsw::<f32, DistL2>::new(self.max_nb_connection, n, max_layer, self.ef_construction, DistL2 {});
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
                .map(|j| {
                    let b = &flat[j * dim..(j + 1) * dim];
                    (j, a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt())
                })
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

    fn grid(n: usize) -> Vec<ImageState> {
        (0..n)
            .map(|i| {
                let (x, y) = ((i % 13) as f64 * 7.0, (i / 13) as f64 * 5.0 + (i % 3) as f64 * 0.3);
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
    fn neighbours_exclude_self_and_are_sorted() {
        let nodes = grid(60);
        for (i, list) in ImageExactKnn.k_nearest(&nodes, 5).expect("ok").iter().enumerate() {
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
