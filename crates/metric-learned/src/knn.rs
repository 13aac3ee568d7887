//! k-nearest under the learned distance: exact (every pair, batched) and
//! fast (a candidate set re-ranked by the network).

use kspace_types::{AsImageState, ImageState, KNearest, MetricError, TopK};

use crate::metric::push_pair;
use crate::{LearnedError, LearnedMetric};

fn metric_err(e: LearnedError) -> MetricError {
    MetricError::new("learned", e)
}

/// Rows per network call when scanning all pairs: small batches keep the
/// activations in cache (2,048 measured fastest on 2 cores).
const ROWS_PER_CALL: usize = 2_048;

fn check_all<S: AsImageState>(metric: &LearnedMetric, nodes: &[S]) -> Result<(), MetricError> {
    nodes
        .iter()
        .try_for_each(|n| metric.check(n.image_state()))
        .map_err(metric_err)
}

/// Exact k-nearest under the learned distance: the network evaluates every
/// ordered pair (`n^2`), in blocks of whole rows.
#[derive(Debug, Clone, Copy)]
pub struct LearnedExactKnn<'a>(pub &'a LearnedMetric);

/// Every ordered pair, `distances` giving those from a block of whole
/// source rows (`rows` of them, to every node, in order); for each node,
/// its `keep` nearest others by those distances, ascending, ties by index.
fn all_pairs_top(
    n: usize,
    rows: usize,
    keep: usize,
    mut distances: impl FnMut(std::ops::Range<usize>) -> Result<Vec<f64>, MetricError>,
) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
    let mut out = Vec::with_capacity(n);
    for start in (0..n).step_by(rows.max(1)) {
        let end = (start + rows.max(1)).min(n);
        let d = distances(start..end)?;
        for (r, i) in (start..end).enumerate() {
            let mut top = TopK::new(keep);
            for (j, &dj) in d[r * n..(r + 1) * n].iter().enumerate() {
                if j != i {
                    top.push(j, dj);
                }
            }
            out.push(top.into_sorted());
        }
    }
    Ok(out)
}

/// Pairs a block of the exact search lays out at a time: whole source
/// rows, about this many pairs (the first layer's shares are computed once
/// a block).
const EXACT_BLOCK_PAIRS: usize = 256 * ROWS_PER_CALL;

impl<S: AsImageState> KNearest<S> for LearnedExactKnn<'_> {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        check_all(self.0, nodes)?;
        let n = nodes.len();
        let states: Vec<&ImageState> = nodes.iter().map(AsImageState::image_state).collect();
        all_pairs_top(n, EXACT_BLOCK_PAIRS / n.max(1), k, |sources| {
            self.0
                .distances_indexed(
                    &states,
                    sources.flat_map(|i| (0..n).map(move |j| (i, j))),
                    EXACT_BLOCK_PAIRS / ROWS_PER_CALL,
                )
                .map_err(metric_err)
        })
    }
}

/// The learned k-nearest screened in reduced precision: every ordered pair
/// through the model's folded weights with the large hidden layers in
/// bfloat16 (about twice as fast on CPUs with bfloat16 dot products), then
/// each node's best `k + extra` by that screen scored again in `f32`, as
/// [`LearnedExactKnn`] scores them: the weights are the exact search's,
/// and so are the neighbours wherever the screen's error (about 0.06 % of
/// a distance on the demo's model) does not push a true neighbour below
/// `k + extra` others. Its recall against [`LearnedExactKnn`] is measured
/// in the tests and `docs/benchmarks.md`.
///
/// Needs the model's folded weights (`MODEL.folded.ot`, written by
/// training); a model without them is an error, not a silent fallback.
#[derive(Debug, Clone, Copy)]
pub struct LearnedScreenedKnn<'a> {
    /// The metric.
    pub metric: &'a LearnedMetric,
    /// Candidates beyond `k` scored again in `f32`.
    pub extra: usize,
}

impl<'a> LearnedScreenedKnn<'a> {
    /// `extra` = 25.
    pub fn new(metric: &'a LearnedMetric) -> Self {
        Self { metric, extra: 25 }
    }
}

impl<S: AsImageState> KNearest<S> for LearnedScreenedKnn<'_> {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        check_all(self.metric, nodes)?;
        let n = nodes.len();
        let states: Vec<&ImageState> = nodes.iter().map(AsImageState::image_state).collect();
        let rows = EXACT_BLOCK_PAIRS / n.max(1);
        let shortlist = all_pairs_top(n, rows, k.saturating_add(self.extra), |sources| {
            self.metric
                .screen_indexed(
                    &states,
                    sources.flat_map(|i| (0..n).map(move |j| (i, j))),
                    EXACT_BLOCK_PAIRS / ROWS_PER_CALL,
                )
                .ok_or_else(|| {
                    metric_err(LearnedError::Inference(
                        "the screened search needs the model's folded weights (MODEL.folded.ot, written by model train); the exact search runs without them".into(),
                    ))
                })?
                .map_err(metric_err)
        })?;
        let d = self
            .metric
            .distances_indexed(
                &states,
                shortlist
                    .iter()
                    .enumerate()
                    .flat_map(|(i, c)| c.iter().map(move |&(j, _)| (i, j))),
                64,
            )
            .map_err(metric_err)?;
        let mut at = 0;
        Ok(shortlist
            .iter()
            .map(|c| {
                let mut top = TopK::new(k);
                for &(j, _) in c {
                    top.push(j, d[at]);
                    at += 1;
                }
                top.into_sorted()
            })
            .collect())
    }
}

/// Fast k-nearest under the learned distance: each node's candidates are
/// its nearest nodes in a learned embedding (the predicted displacement
/// from a central reference state, which behaves like joint coordinates)
/// and in image space; the network re-ranks only those.
///
/// Exact when every true neighbour is a candidate; the recall against
/// [`LearnedExactKnn`] is measured in the tests and `docs/benchmarks.md`.
#[derive(Debug, Clone, Copy)]
pub struct LearnedFastKnn<'a> {
    /// The metric.
    pub metric: &'a LearnedMetric,
    /// Candidates from the embedding.
    pub embedding_candidates: usize,
    /// Candidates from image space.
    pub image_candidates: usize,
    /// Forward passes' worth of candidate pairs laid out at a time (each
    /// 2,048 rows): the memory the pairs take, whatever the node count.
    /// Beside them the search holds each node's candidates and, over more
    /// than one block, a table of every node's first-layer share as a
    /// pair's `to` (2 KB a node on the demo's 512-wide model, at most 1
    /// GiB; past that, each block computes its own). The distances depend
    /// on neither.
    pub block_passes: usize,
}

impl<'a> LearnedFastKnn<'a> {
    /// Default candidate counts: 56 from the embedding, 8 from image space
    /// (recall@25 0.987 against the exact search on a fresh checkout's
    /// model at the authors' size; see `docs/benchmarks.md`).
    pub fn new(metric: &'a LearnedMetric) -> Self {
        let (embedding_candidates, image_candidates) = Self::defaults();
        Self {
            metric,
            embedding_candidates,
            image_candidates,
            block_passes: 64,
        }
    }

    /// The default candidate counts: from the embedding, from image space.
    pub fn defaults() -> (usize, usize) {
        (56, 8)
    }

    /// The embedding of every node: the predicted displacement from the
    /// node nearest the mean image state.
    fn embed(&self, states: &[&ImageState]) -> Result<Vec<f64>, LearnedError> {
        let dim = states[0].as_flat().len();
        let mut mean = vec![0.0; dim];
        for s in states {
            mean.iter_mut()
                .zip(s.as_flat())
                .for_each(|(m, v)| *m += v / states.len() as f64);
        }
        let reference = states
            .iter()
            .enumerate()
            .map(|(i, s)| (i, kspace_types::squared_distance(s.as_flat(), &mean)))
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
            .map_or(0, |(i, _)| i);
        let r = states[reference];
        let mut inputs = Vec::with_capacity(states.len() * 4 * self.metric.n_keypoints());
        for s in states {
            push_pair(&mut inputs, r, s);
        }
        Ok(self
            .metric
            .run(&inputs)?
            .into_iter()
            .map(f64::from)
            .collect())
    }
}

impl<S: AsImageState> KNearest<S> for LearnedFastKnn<'_> {
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError> {
        Ok(self.k_nearest_scored(nodes, k)?.0)
    }

    /// Every candidate's distance is kept (about 58 a node by default):
    /// most of a roadmap's reverse edges are among them.
    fn k_nearest_scored(
        &self,
        nodes: &[S],
        k: usize,
    ) -> Result<(Vec<Vec<(usize, f64)>>, Vec<Vec<(usize, f64)>>), MetricError> {
        check_all(self.metric, nodes)?;
        let n = nodes.len();
        if n == 0 {
            return Ok((Vec::new(), Vec::new()));
        }
        let states: Vec<&ImageState> = nodes.iter().map(AsImageState::image_state).collect();
        let embedding = self.embed(&states).map_err(metric_err)?;
        let by_embedding = metric_image::exact_knn_flat(
            &embedding,
            self.metric.n_joints(),
            self.embedding_candidates.max(k),
        );
        let flat: Vec<f64> = states
            .iter()
            .flat_map(|s| s.as_flat().iter().copied())
            .collect();
        let by_image =
            metric_image::exact_knn_flat(&flat, states[0].as_flat().len(), self.image_candidates);
        let candidates: Vec<Vec<usize>> = by_embedding
            .iter()
            .zip(&by_image)
            .map(|(e, i)| {
                let mut c: Vec<usize> = e.iter().chain(i).map(|p| p.0).collect();
                c.sort_unstable();
                c.dedup();
                c
            })
            .collect();
        let d = self
            .metric
            .distances_indexed(
                &states,
                candidates
                    .iter()
                    .enumerate()
                    .flat_map(|(i, c)| c.iter().map(move |&j| (i, j))),
                self.block_passes,
            )
            .map_err(metric_err)?;
        let mut at = 0;
        let mut lists = Vec::with_capacity(n);
        let mut scored = Vec::with_capacity(n);
        for c in &candidates {
            let mut top = TopK::new(k);
            let mut all = Vec::with_capacity(c.len());
            for &j in c {
                top.push(j, d[at]);
                all.push((j, d[at]));
                at += 1;
            }
            lists.push(top.into_sorted());
            scored.push(all);
        }
        Ok((lists, scored))
    }
}
