//! [`KdTree`]: exact nearest rows of a flat matrix under the Euclidean
//! distance, for the k-nearest searches that build roadmaps and the joins
//! that put a query's own start and goal into one.

use crate::{TopK, squared_distance, squared_distance_exceeds};

/// Rows per leaf.
const LEAF: usize = 12;

/// Rows of a node its split coordinate is chosen from, at most about.
const SPREAD_SAMPLE: usize = 256;

/// A k-d tree over the rows of a flat `n x dim` matrix (row-major): splits
/// on the widest coordinate at the median.
///
/// The data it is made for (keypoints along an arm, joint angles) lie near
/// a low-dimensional manifold (a few joints), where such trees prune well
/// however many coordinates there are. Every answer is the brute-force
/// one: distances are [`squared_distance`]'s square roots, ties break by
/// row index.
///
/// ```
/// use kspace_types::KdTree;
///
/// // Four rows of two coordinates.
/// let tree = KdTree::new(vec![0.0, 0.0, 3.0, 4.0, 1.0, 0.0, 0.0, 1.0], 2);
/// assert_eq!(tree.nearest(&[0.0, 0.0], 2, Some(0)), vec![(2, 1.0), (3, 1.0)]);
/// assert_eq!(tree.within(&[0.0, 0.0], 1.0), vec![0, 2, 3]);
/// ```
///
/// # Performance
/// Building partitions the rows `log n` times (about 0.15 s at 295,000 rows
/// of 18 coordinates, one core); a query visits the leaves near the point
/// (tens of microseconds there for the 25 nearest).
#[derive(Debug, Clone)]
pub struct KdTree {
    flat: Vec<f64>,
    dim: usize,
    /// Row indices, leaves' rows contiguous.
    idx: Vec<u32>,
    nodes: Vec<KdNode>,
    /// How far below the pruning bound a row may lie and still be looked
    /// at: covers the rounding of the bounds (coordinates differ by
    /// `1e-9` of the largest coordinate).
    slack: f64,
}

/// A node over `idx[lo..hi]`: a leaf, or split on `dim` at `split` into
/// two children.
#[derive(Debug, Clone)]
struct KdNode {
    lo: u32,
    hi: u32,
    dim: u32,
    split: f64,
    children: Option<(u32, u32)>,
}

impl KdTree {
    /// The tree over the rows of `flat`, `dim` coordinates each.
    ///
    /// # Panics
    /// When `dim` is 0 or does not divide `flat.len()`, or there are
    /// `u32::MAX` rows or more.
    pub fn new(flat: Vec<f64>, dim: usize) -> Self {
        assert!(
            dim > 0 && flat.len().is_multiple_of(dim),
            "a k-d tree needs whole rows of dim > 0 coordinates ({} values, dim {dim})",
            flat.len()
        );
        let n = flat.len() / dim;
        let n_u32 = u32::try_from(n).expect("a k-d tree holds fewer than u32::MAX rows");
        let mut idx: Vec<u32> = (0..n_u32).collect();
        let leaf = |lo: usize, hi: usize| KdNode {
            lo: lo as u32,
            hi: hi as u32,
            dim: 0,
            split: 0.0,
            children: None,
        };
        let mut nodes = Vec::with_capacity(2 * n / LEAF + 1);
        nodes.push(leaf(0, n));
        let mut todo = vec![0usize];
        let (mut lower, mut upper) = (vec![0.0; dim], vec![0.0; dim]);
        while let Some(at) = todo.pop() {
            let (lo, hi) = (nodes[at].lo as usize, nodes[at].hi as usize);
            if hi - lo <= LEAF {
                continue;
            }
            // The spread of every coordinate, each row read whole, over
            // at most about `SPREAD_SAMPLE` rows spaced evenly (all of
            // them when those all agree): any split keeps the answers
            // exact, and a sample finds the widest coordinate of a large
            // node as well as all its rows would.
            let (mut best_dim, mut best_spread) = (0, -1.0);
            let mut step = ((hi - lo) / SPREAD_SAMPLE).max(1);
            loop {
                lower.fill(f64::INFINITY);
                upper.fill(f64::NEG_INFINITY);
                for &i in idx[lo..hi].iter().step_by(step) {
                    let row = &flat[i as usize * dim..(i as usize + 1) * dim];
                    for ((a, b), &x) in lower.iter_mut().zip(upper.iter_mut()).zip(row) {
                        *a = if x < *a { x } else { *a };
                        *b = if x > *b { x } else { *b };
                    }
                }
                for (d, (a, b)) in lower.iter().zip(&upper).enumerate() {
                    if b - a > best_spread {
                        (best_dim, best_spread) = (d, b - a);
                    }
                }
                if best_spread > 0.0 || step == 1 {
                    break;
                }
                step = 1;
            }
            if best_spread <= 0.0 {
                continue; // all equal (or not numbers): a leaf
            }
            let mid = lo + (hi - lo) / 2;
            idx[lo..hi].select_nth_unstable_by(mid - lo, |&a, &b| {
                let (x, y) = (
                    flat[a as usize * dim + best_dim],
                    flat[b as usize * dim + best_dim],
                );
                x.total_cmp(&y).then(a.cmp(&b))
            });
            let split = flat[idx[mid] as usize * dim + best_dim];
            let left = nodes.len();
            nodes.push(leaf(lo, mid));
            nodes.push(leaf(mid, hi));
            nodes[at].dim = best_dim as u32;
            nodes[at].split = split;
            nodes[at].children = Some((left as u32, left as u32 + 1));
            todo.push(left);
            todo.push(left + 1);
        }
        let scale = flat.iter().fold(0.0f64, |m, x| m.max(x.abs())).max(1.0);
        Self {
            flat,
            dim,
            idx,
            nodes,
            slack: 1e-9 * scale,
        }
    }

    /// Rows.
    pub fn len(&self) -> usize {
        self.idx.len()
    }

    /// Whether it has no rows.
    pub fn is_empty(&self) -> bool {
        self.idx.is_empty()
    }

    /// Coordinates per row.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Row `i`.
    ///
    /// # Panics
    /// When `i >= self.len()`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.flat[i * self.dim..(i + 1) * self.dim]
    }

    /// The `k` rows nearest `point` as `(row, distance)`, ascending by
    /// distance then row, leaving out row `skip` (a row's own neighbours).
    /// A `point` with fewer or more coordinates than the rows is compared
    /// on the ones they share.
    pub fn nearest(&self, point: &[f64], k: usize, skip: Option<usize>) -> Vec<(usize, f64)> {
        struct Nearest<'p> {
            point: &'p [f64],
            skip: Option<usize>,
            top: TopK,
        }
        impl Collect for Nearest<'_> {
            fn reach(&self) -> f64 {
                self.top.threshold()
            }
            fn offer(&mut self, j: usize, row: &[f64]) {
                if Some(j) == self.skip {
                    return;
                }
                let threshold = self.top.threshold();
                let limit = threshold * threshold * (1.0 + 1e-12);
                if !squared_distance_exceeds(self.point, row, limit) {
                    self.top.push(j, squared_distance(self.point, row).sqrt());
                }
            }
        }
        if k == 0 {
            return Vec::new();
        }
        let mut nearest = Nearest {
            point,
            skip,
            top: TopK::new(k),
        };
        self.walk(point, &mut nearest);
        nearest.top.into_sorted()
    }

    /// Every row within `radius` of `point` (its [`squared_distance`] at
    /// most `radius^2`), ascending by row. None for a `radius` that is
    /// negative or not a number.
    pub fn within(&self, point: &[f64], radius: f64) -> Vec<usize> {
        struct Within<'p> {
            point: &'p [f64],
            radius: f64,
            found: Vec<usize>,
        }
        impl Collect for Within<'_> {
            fn reach(&self) -> f64 {
                self.radius
            }
            fn offer(&mut self, j: usize, row: &[f64]) {
                let limit = self.radius * self.radius;
                if !squared_distance_exceeds(self.point, row, limit * (1.0 + 1e-12))
                    && squared_distance(self.point, row) <= limit
                {
                    self.found.push(j);
                }
            }
        }
        if radius.is_nan() || radius < 0.0 {
            return Vec::new();
        }
        let mut within = Within {
            point,
            radius,
            found: Vec::new(),
        };
        self.walk(point, &mut within);
        within.found.sort_unstable();
        within.found
    }

    /// Walks the tree depth first, nearer side first, skipping every
    /// subtree that lies (by more than the slack) beyond the collector's
    /// reach, and offers it each row of the leaves it reaches.
    fn walk(&self, point: &[f64], collect: &mut impl Collect) {
        if self.is_empty() {
            return;
        }
        // (node, lower bound on the distance of its rows)
        let mut todo: Vec<(usize, f64)> = vec![(0, 0.0)];
        while let Some((at, bound)) = todo.pop() {
            if bound - self.slack > collect.reach() {
                continue;
            }
            let node = &self.nodes[at];
            match node.children {
                None => {
                    for &j in &self.idx[node.lo as usize..node.hi as usize] {
                        collect.offer(j as usize, self.row(j as usize));
                    }
                }
                Some((l, r)) => {
                    let gap = point.get(node.dim as usize).map_or(0.0, |x| x - node.split);
                    // Rows equal to the split lie on both sides of the
                    // median, so the far side's bound is the plane's gap.
                    let (near, far) = if gap < 0.0 { (l, r) } else { (r, l) };
                    todo.push((far as usize, bound.max(gap.abs())));
                    todo.push((near as usize, bound));
                }
            }
        }
    }
}

/// What a walk of the tree gathers.
trait Collect {
    /// How far from the point a row may lie and still matter.
    fn reach(&self) -> f64;
    /// A row the walk reached.
    fn offer(&mut self, j: usize, row: &[f64]);
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Brute force: every row's distance, the `k` smallest, ties by row.
    fn brute_nearest(
        flat: &[f64],
        dim: usize,
        p: &[f64],
        k: usize,
        skip: Option<usize>,
    ) -> Vec<(usize, f64)> {
        let mut top = TopK::new(k);
        for (j, row) in flat.chunks(dim).enumerate() {
            if Some(j) != skip {
                top.push(j, squared_distance(p, row).sqrt());
            }
        }
        top.into_sorted()
    }

    /// Rows on a coarse grid (so many tie) with some repeated exactly.
    fn rows(dim: usize) -> impl Strategy<Value = Vec<f64>> {
        (1usize..120).prop_flat_map(move |n| {
            proptest::collection::vec(0u8..6, n * dim)
                .prop_map(|v| v.into_iter().map(f64::from).collect())
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        #[test]
        fn nearest_and_within_are_the_brute_force_answers(
            flat in rows(3),
            point in proptest::collection::vec(-1.0f64..7.0, 3),
            k in 0usize..30,
            radius in 0.0f64..5.0,
        ) {
            let tree = KdTree::new(flat.clone(), 3);
            prop_assert_eq!(tree.nearest(&point, k, None), brute_nearest(&flat, 3, &point, k, None));
            let skip = Some(k % tree.len());
            let own = tree.row(k % tree.len()).to_vec();
            prop_assert_eq!(tree.nearest(&own, k, skip), brute_nearest(&flat, 3, &own, k, skip));
            let brute: Vec<usize> = flat
                .chunks(3)
                .enumerate()
                .filter(|(_, row)| squared_distance(&point, row) <= radius * radius)
                .map(|(j, _)| j)
                .collect();
            prop_assert_eq!(tree.within(&point, radius), brute);
            // Exactly on the boundary: a row at distance r is within r.
            prop_assert!(tree.within(&own, 0.0).contains(&(k % tree.len())));
        }
    }

    /// Nodes of more than `SPREAD_SAMPLE` rows choose their split from a
    /// sample; the answers stay the brute-force ones, also where the
    /// sampled rows all agree and the rest do not.
    #[test]
    fn large_nodes_split_on_a_sample_and_stay_exact() {
        let dim = 4;
        let mut flat = Vec::new();
        let mut x: u64 = 7;
        for i in 0..5_000 {
            for _ in 0..dim {
                x = x
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                // Every 16th row at the origin: a sample of a large node
                // may see only those.
                flat.push(if i % 16 == 0 {
                    0.0
                } else {
                    ((x >> 33) % 9) as f64
                });
            }
        }
        let tree = KdTree::new(flat.clone(), dim);
        for p in [
            [0.0; 4],
            [4.0, 4.0, 4.0, 4.0],
            [8.5, 0.5, 3.0, 7.0],
            [-3.0, 9.0, 9.0, 1.0],
        ] {
            for k in [1, 25, 400] {
                assert_eq!(
                    tree.nearest(&p, k, None),
                    brute_nearest(&flat, dim, &p, k, None)
                );
            }
            let brute: Vec<usize> = (0..5_000)
                .filter(|&j| squared_distance(&p, tree.row(j)) <= 9.0)
                .collect();
            assert_eq!(tree.within(&p, 3.0), brute);
        }
    }

    #[test]
    fn an_empty_tree_and_bad_radii_give_nothing() {
        let tree = KdTree::new(Vec::new(), 2);
        assert!(tree.is_empty());
        assert!(tree.nearest(&[0.0, 0.0], 3, None).is_empty());
        let tree = KdTree::new(vec![0.0, 0.0, 1.0, 1.0], 2);
        assert!(tree.within(&[0.0, 0.0], -1.0).is_empty());
        assert!(tree.within(&[0.0, 0.0], f64::NAN).is_empty());
        assert_eq!(tree.within(&[0.0, 0.0], f64::INFINITY), vec![0, 1]);
        assert_eq!(
            tree.nearest(&[1.0, 1.0], 5, None),
            vec![(1, 0.0), (0, 2f64.sqrt())]
        );
    }

    #[test]
    #[should_panic(expected = "whole rows")]
    fn a_partial_row_is_refused() {
        let _ = KdTree::new(vec![0.0; 5], 2);
    }
}
