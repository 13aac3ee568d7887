//! The seams between crates: metrics, edge checkers, robots and cameras.

use crate::ImageState;

/// A boxed error from an implementation the trait does not know.
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A metric could not evaluate a distance (a model failed, a state lacks
/// the data the metric needs).
#[derive(Debug, thiserror::Error)]
#[error("{metric} metric: {source}")]
pub struct MetricError {
    /// Name of the metric that failed.
    pub metric: String,
    /// What went wrong.
    #[source]
    pub source: BoxError,
}

impl MetricError {
    /// Wraps an error of the named metric.
    pub fn new(metric: impl Into<String>, source: impl Into<BoxError>) -> Self {
        Self {
            metric: metric.into(),
            source: source.into(),
        }
    }
}

/// A distance between states, used to pick roadmap neighbours and weigh
/// edges. It may be asymmetric (the learned metric is); then roadmaps built
/// with it are directed.
pub trait Metric<S> {
    /// A short name (`"image"`, `"joint"`, `"learned"`), stored in roadmaps.
    fn name(&self) -> &str;

    /// Whether `distance(a, b) == distance(b, a)` always holds.
    fn is_symmetric(&self) -> bool;

    /// Whether the metric satisfies the triangle inequality, so that the
    /// distance to the goal is an admissible A* heuristic.
    fn is_true_metric(&self) -> bool;

    /// The distance from `from` to `to`.
    ///
    /// # Errors
    /// When the metric cannot evaluate these states.
    fn distance(&self, from: &S, to: &S) -> Result<f64, MetricError>;

    /// Distances from one state to many; implementations batch this.
    ///
    /// # Errors
    /// As [`Metric::distance`].
    fn distances_from(&self, from: &S, to: &[S]) -> Result<Vec<f64>, MetricError> {
        to.iter().map(|t| self.distance(from, t)).collect()
    }

    /// Distances from many states to one; implementations batch this.
    ///
    /// # Errors
    /// As [`Metric::distance`].
    fn distances_to(&self, from: &[S], to: &S) -> Result<Vec<f64>, MetricError> {
        from.iter().map(|f| self.distance(f, to)).collect()
    }
}

/// Finds each node's k nearest other nodes under some metric: the
/// neighbour search that roadmap building plugs in (exact, HNSW, or a
/// learned metric's batched search).
pub trait KNearest<S> {
    /// For every node `i`, up to `k` pairs `(j, distance(i, j))` with
    /// `j != i`, ascending by distance, ties broken by index.
    ///
    /// # Errors
    /// When the metric cannot evaluate the nodes.
    fn k_nearest(&self, nodes: &[S], k: usize) -> Result<Vec<Vec<(usize, f64)>>, MetricError>;
}

/// Keeps the `k` smallest `(index, distance)` pairs, ascending by distance
/// then index: the ordering every [`KNearest`] implementation promises.
/// NaN distances sort last.
pub fn select_k_smallest(mut candidates: Vec<(usize, f64)>, k: usize) -> Vec<(usize, f64)> {
    let cmp = |a: &(usize, f64), b: &(usize, f64)| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0));
    if candidates.len() > k && k > 0 {
        candidates.select_nth_unstable_by(k - 1, cmp);
        candidates.truncate(k);
    } else if k == 0 {
        candidates.clear();
    }
    candidates.sort_by(cmp);
    candidates
}

/// Keeps the `k` smallest `(index, distance)` pairs pushed into it, in
/// O(log k) per accepted candidate and O(1) per rejected one: the bounded
/// selection every k-nearest scan uses. Ordering as [`select_k_smallest`].
#[derive(Debug, Clone)]
pub struct TopK {
    k: usize,
    heap: std::collections::BinaryHeap<TopKEntry>,
    /// The largest kept distance once `k` are kept (else +inf): anything
    /// farther is rejected with one comparison.
    threshold: f64,
}

#[derive(Debug, Clone, Copy)]
struct TopKEntry(f64, usize);

impl PartialEq for TopKEntry {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == std::cmp::Ordering::Equal
    }
}
impl Eq for TopKEntry {}
impl PartialOrd for TopKEntry {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for TopKEntry {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0).then(self.1.cmp(&other.1))
    }
}

impl TopK {
    /// An empty selection of at most `k`.
    pub fn new(k: usize) -> Self {
        Self {
            k,
            heap: std::collections::BinaryHeap::with_capacity(k + 1),
            threshold: f64::INFINITY,
        }
    }

    /// Offers a candidate.
    #[inline]
    pub fn push(&mut self, idx: usize, distance: f64) {
        if distance > self.threshold || self.k == 0 {
            return;
        }
        let e = TopKEntry(distance, idx);
        if self.heap.len() < self.k {
            self.heap.push(e);
        } else if let Some(mut worst) = self.heap.peek_mut()
            && e < *worst
        {
            *worst = e;
        }
        if self.heap.len() == self.k {
            self.threshold = self.heap.peek().map_or(f64::INFINITY, |w| w.0);
        }
    }

    /// The largest kept distance once `k` are kept, else +inf.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The kept pairs, ascending by distance then index.
    pub fn into_sorted(self) -> Vec<(usize, f64)> {
        self.heap
            .into_sorted_vec()
            .into_iter()
            .map(|e| (e.1, e.0))
            .collect()
    }
}

/// Decides whether moving between two states is free of collision.
pub trait EdgeChecker<S> {
    /// The error for states the checker cannot judge (say, a keypoint
    /// count that does not match).
    type Error: std::error::Error + Send + Sync + 'static;

    /// Whether the robot at `state` is clear of every obstacle.
    ///
    /// # Errors
    /// When the state cannot be judged.
    fn state_free(&self, state: &S) -> Result<bool, Self::Error>;

    /// Whether the motion from `from` to `to` is clear of every obstacle.
    ///
    /// # Errors
    /// When the states cannot be judged.
    fn edge_free(&self, from: &S, to: &S) -> Result<bool, Self::Error>;
}

/// A hardware or simulation failure.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DeviceError {
    /// A command was refused before reaching the robot (wrong length,
    /// non-finite, over the limits).
    #[error("command refused: {0}")]
    CommandRefused(String),
    /// The device reported a fault or stopped answering.
    #[error("device fault: {0}")]
    Fault(String),
    /// Any other backend error.
    #[error(transparent)]
    Other(BoxError),
}

/// A robot driven by joint velocities. No joint positions: vision-only
/// control has none at run time.
pub trait VelocityRobot {
    /// Number of joints the controller commands.
    fn n_joints(&self) -> usize;

    /// Largest |velocity| each commanded joint accepts, rad/s.
    fn velocity_limits_rad_s(&self) -> Vec<f64>;

    /// Applies `qdot_rad_s` for `duration_secs`, then returns. A
    /// simulator integrates; hardware streams the command for that long.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a wrong length, non-finite or
    /// over-limit command (the robot is then stopped), or a device fault.
    fn command_velocity(
        &mut self,
        qdot_rad_s: &[f64],
        duration_secs: f64,
    ) -> Result<(), DeviceError>;

    /// Commands zero velocity.
    ///
    /// # Errors
    /// A device fault.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

/// What a keypoint tracker saw in one frame: each keypoint's pixel position,
/// or `None` when it was not detected (occluded, out of view).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    /// Capture time, seconds since the source started.
    pub t_secs: f64,
    /// One entry per keypoint, in pixels.
    pub keypoints_px: Vec<Option<[f64; 2]>>,
}

impl Observation {
    /// The full image state when every keypoint was seen, else `None`.
    pub fn complete_state(&self) -> Option<ImageState> {
        let points: Option<Vec<[f64; 2]>> = self.keypoints_px.iter().copied().collect();
        ImageState::new(&points?).ok()
    }

    /// Indices of the keypoints that were not seen.
    pub fn missing(&self) -> Vec<usize> {
        self.keypoints_px
            .iter()
            .enumerate()
            .filter_map(|(i, k)| k.is_none().then_some(i))
            .collect()
    }
}

/// A camera with a keypoint tracker: images in, keypoints out.
pub trait KeypointCamera {
    /// Number of keypoints each observation holds.
    fn n_keypoints(&self) -> usize;

    /// Captures one frame and returns its keypoints.
    ///
    /// # Errors
    /// A device fault.
    fn capture(&mut self) -> Result<Observation, DeviceError>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn select_k_smallest_orders_by_distance_then_index() {
        let c = vec![(0, 3.0), (1, 1.0), (2, 2.0), (3, 1.0), (4, f64::NAN)];
        assert_eq!(
            select_k_smallest(c.clone(), 3),
            vec![(1, 1.0), (3, 1.0), (2, 2.0)]
        );
        assert_eq!(select_k_smallest(c.clone(), 0), vec![]);
        assert_eq!(select_k_smallest(c, 10).len(), 5);
    }

    #[test]
    fn top_k_equals_select_k_smallest() {
        let c: Vec<(usize, f64)> = (0..50).map(|i| (i, ((i * 37) % 11) as f64)).collect();
        let mut t = TopK::new(7);
        for &(i, d) in &c {
            t.push(i, d);
        }
        assert_eq!(t.into_sorted(), select_k_smallest(c, 7));
    }

    #[test]
    fn observation_with_missing_keypoint_is_incomplete() {
        let obs = Observation {
            t_secs: 0.0,
            keypoints_px: vec![Some([1.0, 2.0]), None, Some([3.0, 4.0])],
        };
        assert!(obs.complete_state().is_none());
        assert_eq!(obs.missing(), vec![1]);
    }
}
