//! The seams between crates: metrics, edge checkers, robots and cameras.

use crate::{ImageState, JointLimits};

/// A boxed error from an implementation the trait does not know.
pub type BoxError = Box<dyn std::error::Error + Send + Sync + 'static>;

/// A metric could not evaluate a distance (a model failed, a state lacks
/// the data the metric needs).
#[derive(Debug, thiserror::Error)]
#[error("{metric} metric: {cause}")]
pub struct MetricError {
    /// Name of the metric that failed.
    pub metric: String,
    /// What went wrong (in the message: errors are said once, not again
    /// as a source).
    pub cause: BoxError,
}

impl MetricError {
    /// Wraps an error of the named metric.
    pub fn new(metric: impl Into<String>, source: impl Into<BoxError>) -> Self {
        Self {
            metric: metric.into(),
            cause: source.into(),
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

    /// A factor `c > 0` such that `distance(a, b) >= c * ||a - b||` for
    /// all states, `||a - b||` being the image metric's distance (pixels),
    /// or `None` (the default) when there is none. With one, a roadmap
    /// joins an arbitrary start or goal to its exact k nearest nodes
    /// through a k-d tree of the nodes' image states, evaluating the
    /// metric on a few dozen nodes rather than on every one. The image
    /// metric's factor is 1.
    fn image_lower_bound(&self) -> Option<f64> {
        None
    }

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

    /// The distance of each `(from, to)` pair of indices into `nodes`, in
    /// order; implementations batch this (a roadmap's reverse edges are
    /// such pairs, a few per node).
    ///
    /// # Errors
    /// As [`Metric::distance`], and for an index outside `nodes`.
    fn distances_of_pairs(
        &self,
        nodes: &[S],
        pairs: &[(usize, usize)],
    ) -> Result<Vec<f64>, MetricError> {
        pairs
            .iter()
            .map(|&(a, b)| {
                let (from, to) = pair_of(nodes, a, b, self.name())?;
                self.distance(from, to)
            })
            .collect()
    }
}

/// `(nodes[a], nodes[b])`, or the error [`Metric::distances_of_pairs`]
/// gives for an index outside `nodes`.
///
/// # Errors
/// When `a` or `b` is not an index of `nodes`.
pub fn pair_of<'a, S>(
    nodes: &'a [S],
    a: usize,
    b: usize,
    metric: &str,
) -> Result<(&'a S, &'a S), MetricError> {
    match (nodes.get(a), nodes.get(b)) {
        (Some(x), Some(y)) => Ok((x, y)),
        _ => Err(MetricError::new(
            metric,
            format!(
                "pair ({a}, {b}) names a node outside the {} given",
                nodes.len()
            ),
        )),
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

    /// As [`KNearest::k_nearest`], and with it, for every node `i`, the
    /// other pairs `(j, distance(i, j))` the search evaluated on the way,
    /// sorted by `j` (empty when it keeps none): a roadmap takes its
    /// reverse edges' weights from them before asking the metric.
    ///
    /// # Errors
    /// As [`KNearest::k_nearest`].
    #[allow(clippy::type_complexity)]
    fn k_nearest_scored(
        &self,
        nodes: &[S],
        k: usize,
    ) -> Result<(Vec<Vec<(usize, f64)>>, Vec<Vec<(usize, f64)>>), MetricError> {
        Ok((self.k_nearest(nodes, k)?, Vec::new()))
    }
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
    /// A motion from or to a state that is not [`EdgeChecker::state_free`]
    /// must not be free either: planners may drop such a state with all
    /// its edges unchecked.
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
    /// The device could not be reached or opened (no such robot or
    /// camera, a refused connection, a time-out while connecting).
    #[error("device unavailable: {0}")]
    Unavailable(String),
    /// The robot stopped itself (a reflex, a safety function) and said why.
    #[error("robot reflex: {0}")]
    Reflex(String),
    /// The user asked to stop (Ctrl-C, a stop button).
    #[error("interrupted by the user")]
    Interrupted,
    /// A recording has no more frames: its end, not a fault.
    #[error("the recording has ended")]
    Ended,
    /// Any other backend error.
    #[error(transparent)]
    Other(BoxError),
}

/// A robot driven by joint-velocity targets: the streaming interface.
/// No joint positions: vision-only control has none at run time.
///
/// The controller calls [`VelocityRobot::set_velocity_target`] at its own
/// rate; the robot's own loop (1 kHz on a real arm's control box, and in
/// the simulator) tracks the latest target within [`VelocityRobot::limits`]
/// and decelerates to rest when no fresh target arrives within its
/// watchdog deadline. [`VelocityRobot::advance`] lets time pass on the
/// robot's clock: a simulator steps its loop, hardware waits.
///
/// Implementations never send a non-finite or over-limit command to the
/// hardware; a controller that holds one should wrap it in a
/// [`StopGuard`] so that every exit path, panics included, ends at rest.
pub trait VelocityRobot {
    /// Number of joints the controller commands.
    fn n_joints(&self) -> usize;

    /// Which of the arm's joints (0-based) the commands drive, in order.
    fn joint_ids(&self) -> Vec<usize> {
        (0..self.n_joints()).collect()
    }

    /// Velocity, acceleration and jerk limits of the commanded joints.
    fn limits(&self) -> JointLimits;

    /// Largest |velocity| each commanded joint accepts, rad/s.
    fn velocity_limits_rad_s(&self) -> Vec<f64> {
        self.limits().velocity_rad_s().to_vec()
    }

    /// Sets the joint-velocity target the robot's loop tracks from now on;
    /// returns at once.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a wrong length, non-finite or
    /// over-limit target (the robot then decelerates to rest), or a device
    /// fault.
    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError>;

    /// Lets `duration_secs` pass on the robot's clock since the previous
    /// call: a simulator runs its loop for that long, hardware sleeps until
    /// then. Reports a fault that happened meanwhile.
    ///
    /// # Errors
    /// [`DeviceError::CommandRefused`] for a negative or non-finite
    /// duration, or a device fault.
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError>;

    /// Sets the target and lets `duration_secs` pass: one control period.
    ///
    /// # Errors
    /// As [`VelocityRobot::set_velocity_target`] and [`VelocityRobot::advance`].
    fn command_velocity(
        &mut self,
        qdot_rad_s: &[f64],
        duration_secs: f64,
    ) -> Result<(), DeviceError> {
        self.set_velocity_target(qdot_rad_s)?;
        self.advance(duration_secs)
    }

    /// Brings the robot to rest within its limits and returns once it is
    /// there (or the fault that prevented it).
    ///
    /// # Errors
    /// A device fault.
    fn stop(&mut self) -> Result<(), DeviceError>;
}

/// A box or a mutable reference to a robot is the robot.
macro_rules! forward_velocity_robot {
    ($($ty:ty),*) => {$(
        impl<R: VelocityRobot + ?Sized> VelocityRobot for $ty {
            fn n_joints(&self) -> usize {
                (**self).n_joints()
            }
            fn joint_ids(&self) -> Vec<usize> {
                (**self).joint_ids()
            }
            fn limits(&self) -> JointLimits {
                (**self).limits()
            }
            fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
                (**self).set_velocity_target(qdot_rad_s)
            }
            fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
                (**self).advance(duration_secs)
            }
            fn stop(&mut self) -> Result<(), DeviceError> {
                (**self).stop()
            }
        }
    )*};
}

forward_velocity_robot!(Box<R>, &mut R);

/// Joint read-out for **data collection only** (the paper collects on the
/// real robot and may read its encoders there). Nothing that plans or
/// servos takes this trait.
pub trait JointReadout {
    /// All of the arm's joint angles now, rad (not only the commanded ones).
    ///
    /// # Errors
    /// A device fault.
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, DeviceError>;
}

/// Holds a robot and brings it to rest when dropped: on a normal return,
/// an early `?` return and a panic alike. Derefs to the robot.
pub struct StopGuard<'a, R: VelocityRobot + ?Sized> {
    robot: &'a mut R,
}

impl<'a, R: VelocityRobot + ?Sized> StopGuard<'a, R> {
    /// Guards `robot`.
    pub fn new(robot: &'a mut R) -> Self {
        Self { robot }
    }
}

impl<R: VelocityRobot + ?Sized> std::ops::Deref for StopGuard<'_, R> {
    type Target = R;
    fn deref(&self) -> &R {
        self.robot
    }
}

impl<R: VelocityRobot + ?Sized> std::ops::DerefMut for StopGuard<'_, R> {
    fn deref_mut(&mut self) -> &mut R {
        self.robot
    }
}

impl<R: VelocityRobot + ?Sized> Drop for StopGuard<'_, R> {
    fn drop(&mut self) {
        if let Err(e) = self.robot.stop() {
            tracing::error!("stopping the robot failed: {e}");
        }
    }
}

/// A robot and a camera that are separate devices, seen as one rig (the
/// simulator is both at once; a real arm and a camera beside it are not).
#[derive(Debug)]
pub struct Rig<R, C> {
    /// The robot.
    pub robot: R,
    /// The camera with its keypoint tracker.
    pub camera: C,
}

impl<R: VelocityRobot, C> VelocityRobot for Rig<R, C> {
    fn n_joints(&self) -> usize {
        self.robot.n_joints()
    }
    fn joint_ids(&self) -> Vec<usize> {
        self.robot.joint_ids()
    }
    fn limits(&self) -> JointLimits {
        self.robot.limits()
    }
    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        self.robot.set_velocity_target(qdot_rad_s)
    }
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        self.robot.advance(duration_secs)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.robot.stop()
    }
}

impl<R, C: KeypointCamera> KeypointCamera for Rig<R, C> {
    fn n_keypoints(&self) -> usize {
        self.camera.n_keypoints()
    }
    fn image_size_px(&self) -> [u32; 2] {
        self.camera.image_size_px()
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        self.camera.capture()
    }
}

impl<R: JointReadout, C> JointReadout for Rig<R, C> {
    fn read_joints_rad(&mut self) -> Result<Vec<f64>, DeviceError> {
        self.robot.read_joints_rad()
    }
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

    /// Width and height of the camera's images, pixels.
    fn image_size_px(&self) -> [u32; 2];

    /// Waits for the next frame and returns its keypoints. Capture times
    /// increase from frame to frame; a controller treats a frame that is
    /// not newer than the last one as missing.
    ///
    /// # Errors
    /// A device fault, or no frame within the camera's timeout.
    fn capture(&mut self) -> Result<Observation, DeviceError>;
}

/// A box or a mutable reference to a camera is the camera.
macro_rules! forward_keypoint_camera {
    ($($ty:ty),*) => {$(
        impl<C: KeypointCamera + ?Sized> KeypointCamera for $ty {
            fn n_keypoints(&self) -> usize {
                (**self).n_keypoints()
            }
            fn image_size_px(&self) -> [u32; 2] {
                (**self).image_size_px()
            }
            fn capture(&mut self) -> Result<Observation, DeviceError> {
                (**self).capture()
            }
        }
    )*};
}

forward_keypoint_camera!(Box<C>, &mut C);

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

    /// `|a - b|` on numbers, asymmetric by a factor two uphill.
    struct Uphill;

    impl Metric<f64> for Uphill {
        fn name(&self) -> &str {
            "uphill"
        }
        fn is_symmetric(&self) -> bool {
            false
        }
        fn is_true_metric(&self) -> bool {
            false
        }
        fn distance(&self, from: &f64, to: &f64) -> Result<f64, MetricError> {
            Ok(if to > from {
                2.0 * (to - from)
            } else {
                from - to
            })
        }
    }

    #[test]
    fn distances_of_pairs_follow_the_pairs_and_refuse_a_bad_index() {
        let nodes = [0.0, 1.0, 3.0];
        let d = Uphill
            .distances_of_pairs(&nodes, &[(0, 2), (2, 0), (1, 1)])
            .expect("in range");
        assert_eq!(d, vec![6.0, 3.0, 0.0]);
        let err = Uphill
            .distances_of_pairs(&nodes, &[(0, 1), (3, 0)])
            .expect_err("out of range");
        assert_eq!(
            err.to_string(),
            "uphill metric: pair (3, 0) names a node outside the 3 given"
        );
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
