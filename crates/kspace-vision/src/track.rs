//! Keypoint tracking: outlier rejection, filling occluded or missed
//! keypoints from the dataset's image-state manifold, light temporal
//! smoothing, and a per-frame quality.
//!
//! Each frame, [`Tracker::update`]:
//! 1. rejects detections that jump farther than `gate_px` from where the
//!    keypoint was predicted (its last position plus its last velocity);
//! 2. finds the `k` dataset states nearest on the keypoints still seen,
//!    rejects the seen keypoints that disagree with them by more than
//!    `outlier_px` (a swapped or stray detection), and refits;
//! 3. fills every keypoint not seen from those states (inverse-distance
//!    weighted, shifted by their mean offset from what is seen), when they
//!    agree on it: where their spread exceeds `max_fill_spread_px` the seen
//!    keypoints do not pin it down (the wrist's three keypoints hidden
//!    leave joint 6 free), so it coasts on its own prediction if it was
//!    seen within `coast_frames`, and otherwise the frame is lost;
//! 4. blends seen keypoints with the prediction (`alpha`; 1 = no
//!    smoothing, the default, since smoothing adds lag to a servo loop).
//!
//! With fewer than `min_seen` keypoints accepted the frame is lost: no
//! state, and the servo holds the robot still ([`TrackedCamera`] reports
//! the frame as missing).

use kspace_types::{DeviceError, ImageState, KeypointCamera, Observation};

use crate::VisionError;

/// Tuning of a [`Tracker`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerConfig {
    /// Dataset states blended to fill a keypoint.
    pub k: usize,
    /// A detection farther than this from its prediction is rejected, px.
    pub gate_px: f64,
    /// A seen keypoint farther than this from the manifold fit is
    /// rejected, px.
    pub outlier_px: f64,
    /// Fewer accepted keypoints than this and the frame is lost.
    pub min_seen: usize,
    /// Weight of the new detection against the prediction (1 = none).
    pub alpha: f64,
    /// Frames after a lost one before the motion gate applies again.
    pub regain_frames: usize,
    /// A keypoint filled from states that spread wider than this (weighted
    /// RMS about their estimate) is not filled from them, px.
    pub max_fill_spread_px: f64,
    /// An unseen keypoint the manifold cannot fill follows its last
    /// position and velocity for at most this many frames.
    pub coast_frames: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            k: 4,
            gate_px: 40.0,
            outlier_px: 25.0,
            min_seen: 4,
            alpha: 1.0,
            regain_frames: 1,
            max_fill_spread_px: 15.0,
            coast_frames: 3,
        }
    }
}

/// How one frame was tracked.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackQuality {
    /// Keypoints the camera reported.
    pub detected: usize,
    /// Detections rejected (motion gate or manifold disagreement).
    pub rejected: usize,
    /// Keypoints filled from the manifold.
    pub filled: usize,
    /// Keypoints the manifold could not pin down that followed their own
    /// prediction instead.
    pub coasted: usize,
    /// Keypoints neither seen, nor pinned down by the manifold, nor
    /// recently seen (any makes the frame lost).
    pub unresolved: usize,
    /// RMS distance of the accepted keypoints from the manifold fit, px.
    pub fit_rms_px: f64,
    /// Whether the frame gave a state.
    pub ok: bool,
}

/// The tracker. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Tracker {
    manifold: Vec<Vec<[f64; 2]>>,
    n: usize,
    cfg: TrackerConfig,
    last: Option<(f64, Vec<[f64; 2]>)>,
    velocity: Option<Vec<[f64; 2]>>,
    since_lost: usize,
    /// Frames since each keypoint was last seen (accepted).
    unseen_for: Vec<usize>,
    quality: TrackQuality,
}

impl Tracker {
    /// A tracker that fills from `states` (the dataset's, or a roadmap's
    /// nodes).
    ///
    /// # Errors
    /// An empty or inconsistent manifold, or settings out of range.
    pub fn new(states: &[ImageState], cfg: TrackerConfig) -> Result<Self, VisionError> {
        let first = states.first().ok_or(VisionError::EmptyManifold)?;
        let n = first.n_keypoints();
        let mut manifold = Vec::with_capacity(states.len());
        for (index, s) in states.iter().enumerate() {
            if s.n_keypoints() != n {
                return Err(VisionError::KeypointCountMismatch {
                    index,
                    expected: n,
                    found: s.n_keypoints(),
                });
            }
            manifold.push(s.points().collect());
        }
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if cfg.k == 0
            || !positive(cfg.gate_px)
            || !positive(cfg.outlier_px)
            || !positive(cfg.max_fill_spread_px)
        {
            return Err(VisionError::Config(format!(
                "k, gate_px, outlier_px and max_fill_spread_px must be positive: {cfg:?}"
            )));
        }
        if !(cfg.alpha > 0.0 && cfg.alpha <= 1.0) {
            return Err(VisionError::Config(format!(
                "alpha {} must lie in (0, 1]",
                cfg.alpha
            )));
        }
        if cfg.min_seen == 0 || cfg.min_seen > n {
            return Err(VisionError::Config(format!(
                "min_seen {} must lie in 1..={n}",
                cfg.min_seen
            )));
        }
        Ok(Self {
            manifold,
            n,
            cfg,
            last: None,
            velocity: None,
            since_lost: 0,
            unseen_for: vec![usize::MAX; n],
            quality: TrackQuality::default(),
        })
    }

    /// Keypoints per state.
    pub fn n_keypoints(&self) -> usize {
        self.n
    }

    /// How the last frame was tracked.
    pub fn quality(&self) -> &TrackQuality {
        &self.quality
    }

    /// Forgets the history (after a jump, a new run).
    pub fn reset(&mut self) {
        self.last = None;
        self.velocity = None;
        self.unseen_for = vec![usize::MAX; self.n];
    }

    /// The `k` nearest manifold states on the `seen` keypoints of `z`:
    /// (index, squared distance per seen keypoint).
    fn nearest(&self, z: &[Option<[f64; 2]>]) -> Vec<(usize, f64)> {
        let seen: Vec<(usize, [f64; 2])> = z
            .iter()
            .enumerate()
            .filter_map(|(i, p)| p.map(|p| (i, p)))
            .collect();
        let mut top = kspace_types::TopK::new(self.cfg.k);
        for (idx, m) in self.manifold.iter().enumerate() {
            let mut d = 0.0;
            for &(i, p) in &seen {
                d += (m[i][0] - p[0]).powi(2) + (m[i][1] - p[1]).powi(2);
                if d > top.threshold() {
                    break;
                }
            }
            top.push(idx, d);
        }
        let per = seen.len().max(1) as f64;
        top.into_sorted()
            .into_iter()
            .map(|(i, d)| (i, d / per))
            .collect()
    }

    /// The manifold's estimate of every keypoint from the seen ones.
    fn fit(&self, z: &[Option<[f64; 2]>]) -> Vec<[f64; 2]> {
        self.fit_with_spread(z).0
    }

    /// [`Tracker::fit`] and, per keypoint, the weighted RMS distance of the
    /// blended states from the estimate (how well the seen keypoints pin
    /// it down).
    fn fit_with_spread(&self, z: &[Option<[f64; 2]>]) -> (Vec<[f64; 2]>, Vec<f64>) {
        let near = self.nearest(z);
        let mut est = vec![[0.0; 2]; self.n];
        let mut wsum = 0.0;
        let mut shifted: Vec<(f64, Vec<[f64; 2]>)> = Vec::with_capacity(near.len());
        for &(idx, d2) in &near {
            let m = &self.manifold[idx];
            // Shift the state by its mean offset from what is seen.
            let (mut ox, mut oy, mut c) = (0.0, 0.0, 0.0);
            for (i, p) in z.iter().enumerate() {
                if let Some(p) = p {
                    ox += p[0] - m[i][0];
                    oy += p[1] - m[i][1];
                    c += 1.0;
                }
            }
            let (ox, oy) = if c > 0.0 {
                (ox / c, oy / c)
            } else {
                (0.0, 0.0)
            };
            let w = 1.0 / (d2.sqrt() + 0.5);
            let moved: Vec<[f64; 2]> = m.iter().map(|q| [q[0] + ox, q[1] + oy]).collect();
            for (e, q) in est.iter_mut().zip(&moved) {
                e[0] += w * q[0];
                e[1] += w * q[1];
            }
            wsum += w;
            shifted.push((w, moved));
        }
        for e in &mut est {
            e[0] /= wsum;
            e[1] /= wsum;
        }
        let spread = (0..self.n)
            .map(|i| {
                let ss: f64 = shifted
                    .iter()
                    .map(|(w, q)| {
                        w * ((q[i][0] - est[i][0]).powi(2) + (q[i][1] - est[i][1]).powi(2))
                    })
                    .sum();
                (ss / wsum).sqrt()
            })
            .collect();
        (est, spread)
    }

    /// Tracks one observation: the full state, or `None` when the frame is
    /// lost. [`Tracker::quality`] says how it went.
    pub fn update(&mut self, obs: &Observation) -> Option<ImageState> {
        let mut z: Vec<Option<[f64; 2]>> = obs
            .keypoints_px
            .iter()
            .map(|p| p.filter(|p| p[0].is_finite() && p[1].is_finite()))
            .collect();
        z.resize(self.n, None);
        let detected = z.iter().flatten().count();
        // 1. The motion gate, against the prediction; 2. manifold
        // disagreement.
        let prediction = self.predicted(obs.t_secs);
        let rejected = self.gate(&mut z, prediction.as_deref()) + self.reject_outliers(&mut z);
        let seen = z.iter().flatten().count();
        let lost = |coasted, unresolved| TrackQuality {
            detected,
            rejected,
            coasted,
            unresolved,
            fit_rms_px: f64::NAN,
            ..TrackQuality::default()
        };
        if seen < self.cfg.min_seen {
            self.quality = lost(0, 0);
            self.lose(&z);
            return None;
        }
        // 3. Fill (or coast, or lose the frame), 4. smooth.
        let (est, spread) = self.fit_with_spread(&z);
        let (fill, coasted, unresolved) = self.filled(&z, &est, &spread, prediction.as_deref());
        if unresolved > 0 {
            self.quality = lost(coasted, unresolved);
            self.lose(&z);
            return None;
        }
        let (points, rss) = self.smoothed(&z, &est, &fill, prediction.as_deref());
        self.remember(obs.t_secs, &points);
        self.count_unseen(&z);
        self.quality = TrackQuality {
            detected,
            rejected,
            filled: self.n - seen - coasted,
            coasted,
            unresolved: 0,
            fit_rms_px: (rss / seen as f64).sqrt(),
            ok: true,
        };
        ImageState::new(&points).ok()
    }

    /// Where the last frame's points are at `t_secs`, moved on by their
    /// last velocity; `None` before the first frame.
    fn predicted(&self, t_secs: f64) -> Option<Vec<[f64; 2]>> {
        self.last.as_ref().map(|(t, last)| {
            let dt = (t_secs - t).max(0.0);
            match &self.velocity {
                Some(v) => last
                    .iter()
                    .zip(v)
                    .map(|(p, v)| [p[0] + v[0] * dt, p[1] + v[1] * dt])
                    .collect(),
                None => last.clone(),
            }
        })
    }

    /// Drops the detections farther than `gate_px` from the prediction
    /// (once the track has held `regain_frames`); gives how many.
    fn gate(&self, z: &mut [Option<[f64; 2]>], prediction: Option<&[[f64; 2]]>) -> usize {
        let Some(pred) = prediction.filter(|_| self.since_lost >= self.cfg.regain_frames) else {
            return 0;
        };
        let mut rejected = 0;
        for (p, q) in z.iter_mut().zip(pred) {
            if let Some(v) = p
                && (v[0] - q[0]).hypot(v[1] - q[1]) > self.cfg.gate_px
            {
                *p = None;
                rejected += 1;
            }
        }
        rejected
    }

    /// Drops the worst seen keypoint while it lies farther than
    /// `outlier_px` from the fit of the others; gives how many.
    fn reject_outliers(&self, z: &mut [Option<[f64; 2]>]) -> usize {
        let mut rejected = 0;
        loop {
            let seen = z.iter().flatten().count();
            if seen < self.cfg.min_seen {
                return rejected;
            }
            let est = self.fit(z);
            let worst = z
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.map(|p| (i, (p[0] - est[i][0]).hypot(p[1] - est[i][1]))))
                .max_by(|a, b| a.1.total_cmp(&b.1));
            match worst {
                Some((i, r)) if r > self.cfg.outlier_px && seen > self.cfg.min_seen => {
                    // Judge it against the fit of the others.
                    let mut without = z.to_vec();
                    without[i] = None;
                    let e2 = self.fit(&without);
                    let p = z[i].unwrap_or_default();
                    if (p[0] - e2[i][0]).hypot(p[1] - e2[i][1]) > self.cfg.outlier_px {
                        z[i] = None;
                        rejected += 1;
                        continue;
                    }
                    return rejected;
                }
                _ => return rejected,
            }
        }
    }

    /// Each unseen keypoint from the fit `est` where the nodes agree on it
    /// (`spread` within `max_fill_spread_px`), else coasted on the
    /// prediction while it was seen lately, else unresolved: the points,
    /// how many coasted, how many are unresolved.
    fn filled(
        &self,
        z: &[Option<[f64; 2]>],
        est: &[[f64; 2]],
        spread: &[f64],
        prediction: Option<&[[f64; 2]]>,
    ) -> (Vec<[f64; 2]>, usize, usize) {
        let (mut coasted, mut unresolved) = (0, 0);
        let mut fill = est.to_vec();
        for (i, p) in z.iter().enumerate() {
            if p.is_some() || spread[i] <= self.cfg.max_fill_spread_px {
                continue;
            }
            let recent = self.unseen_for[i] < self.cfg.coast_frames;
            match prediction.filter(|_| recent) {
                Some(pred) => {
                    fill[i] = pred[i];
                    coasted += 1;
                }
                None => unresolved += 1,
            }
        }
        (fill, coasted, unresolved)
    }

    /// The frame's points: each seen one blended with the prediction by
    /// `alpha`, each unseen one from `fill`; and the seen ones' residual
    /// sum of squares against the fit `est`.
    fn smoothed(
        &self,
        z: &[Option<[f64; 2]>],
        est: &[[f64; 2]],
        fill: &[[f64; 2]],
        prediction: Option<&[[f64; 2]]>,
    ) -> (Vec<[f64; 2]>, f64) {
        let mut rss = 0.0;
        let points = z
            .iter()
            .enumerate()
            .map(|(i, p)| match p {
                Some(p) => {
                    rss += (p[0] - est[i][0]).powi(2) + (p[1] - est[i][1]).powi(2);
                    match prediction {
                        Some(pred) if self.cfg.alpha < 1.0 => {
                            let a = self.cfg.alpha;
                            [
                                a * p[0] + (1.0 - a) * pred[i][0],
                                a * p[1] + (1.0 - a) * pred[i][1],
                            ]
                        }
                        _ => *p,
                    }
                }
                None => fill[i],
            })
            .collect();
        (points, rss)
    }

    /// Keeps the frame's points at `t_secs` and their velocity since the
    /// last frame.
    fn remember(&mut self, t_secs: f64, points: &[[f64; 2]]) {
        if let Some((t, last)) = &self.last {
            let dt = t_secs - t;
            if dt > 0.0 {
                self.velocity = Some(
                    points
                        .iter()
                        .zip(last)
                        .map(|(p, q)| [(p[0] - q[0]) / dt, (p[1] - q[1]) / dt])
                        .collect(),
                );
            }
        }
        self.last = Some((t_secs, points.to_vec()));
        self.since_lost += 1;
    }

    /// Ages each keypoint's last sighting by a frame (or resets it).
    fn count_unseen(&mut self, z: &[Option<[f64; 2]>]) {
        for (u, p) in self.unseen_for.iter_mut().zip(z) {
            *u = if p.is_some() { 0 } else { u.saturating_add(1) };
        }
    }

    /// Marks the frame lost, and forgets the motion: the last points may
    /// hold keypoints coasted off their truth, and a velocity taken from
    /// them to the next frame's would send the next coast the other way
    /// and farther, cycle after cycle (a study run's feature error grew to
    /// 56,000 px so). The next frame starts the track afresh.
    fn lose(&mut self, z: &[Option<[f64; 2]>]) {
        self.since_lost = 0;
        self.last = None;
        self.velocity = None;
        self.count_unseen(z);
    }
}

/// A [`KeypointCamera`] whose observations went through a [`Tracker`]:
/// complete when the frame was tracked, every keypoint missing when it was
/// lost (so the servo holds the robot still, then stops with a reason).
#[derive(Debug)]
pub struct TrackedCamera<C> {
    camera: C,
    tracker: Tracker,
}

impl<C: KeypointCamera> TrackedCamera<C> {
    /// Tracks `camera`'s keypoints with `tracker`.
    ///
    /// # Errors
    /// When the camera and the tracker disagree on the keypoint count.
    pub fn new(camera: C, tracker: Tracker) -> Result<Self, VisionError> {
        if camera.n_keypoints() != tracker.n_keypoints() {
            return Err(VisionError::KeypointCountMismatch {
                index: 0,
                expected: tracker.n_keypoints(),
                found: camera.n_keypoints(),
            });
        }
        Ok(Self { camera, tracker })
    }

    /// How the last frame was tracked.
    pub fn quality(&self) -> &TrackQuality {
        self.tracker.quality()
    }

    /// The camera.
    pub fn camera(&self) -> &C {
        &self.camera
    }

    /// The camera, mutably.
    pub fn camera_mut(&mut self) -> &mut C {
        &mut self.camera
    }
}

impl<C: KeypointCamera> KeypointCamera for TrackedCamera<C> {
    fn n_keypoints(&self) -> usize {
        self.camera.n_keypoints()
    }
    fn image_size_px(&self) -> [u32; 2] {
        self.camera.image_size_px()
    }
    fn capture(&mut self) -> Result<Observation, DeviceError> {
        let obs = self.camera.capture()?;
        let keypoints_px = match self.tracker.update(&obs) {
            Some(s) => s.points().map(Some).collect(),
            None => vec![None; self.camera.n_keypoints()],
        };
        Ok(Observation {
            t_secs: obs.t_secs,
            keypoints_px,
        })
    }
}

/// A camera that is also the robot stays the robot when tracked.
impl<C: KeypointCamera + kspace_types::VelocityRobot> kspace_types::VelocityRobot
    for TrackedCamera<C>
{
    fn n_joints(&self) -> usize {
        self.camera.n_joints()
    }
    fn joint_ids(&self) -> Vec<usize> {
        self.camera.joint_ids()
    }
    fn limits(&self) -> kspace_types::JointLimits {
        self.camera.limits()
    }
    fn set_velocity_target(&mut self, qdot_rad_s: &[f64]) -> Result<(), DeviceError> {
        self.camera.set_velocity_target(qdot_rad_s)
    }
    fn advance(&mut self, duration_secs: f64) -> Result<(), DeviceError> {
        self.camera.advance(duration_secs)
    }
    fn stop(&mut self) -> Result<(), DeviceError> {
        self.camera.stop()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-link planar arm's three keypoints, for angles a, b.
    fn arm(a: f64, b: f64) -> ImageState {
        let p0 = [320.0, 400.0];
        let p1 = [p0[0] + 120.0 * a.cos(), p0[1] - 120.0 * a.sin()];
        let p2 = [p1[0] + 100.0 * (a + b).cos(), p1[1] - 100.0 * (a + b).sin()];
        let p3 = [p2[0] + 30.0 * (a + b).cos(), p2[1] - 30.0 * (a + b).sin()];
        ImageState::new(&[p0, p1, p2, p3]).unwrap()
    }

    fn manifold() -> Vec<ImageState> {
        let mut v = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                v.push(arm(
                    0.3 + 2.4 * f64::from(i) / 59.0,
                    -1.5 + 3.0 * f64::from(j) / 59.0,
                ));
            }
        }
        v
    }

    fn obs(t: f64, s: &ImageState, hide: &[usize]) -> Observation {
        Observation {
            t_secs: t,
            keypoints_px: s
                .points()
                .enumerate()
                .map(|(i, p)| (!hide.contains(&i)).then_some(p))
                .collect(),
        }
    }

    fn cfg() -> TrackerConfig {
        TrackerConfig {
            min_seen: 2,
            ..TrackerConfig::default()
        }
    }

    #[test]
    fn a_hidden_keypoint_is_filled_near_the_truth() {
        let mut t = Tracker::new(&manifold(), cfg()).unwrap();
        let truth = arm(1.234, 0.567); // between the grid's states
        let s = t.update(&obs(0.0, &truth, &[3])).unwrap();
        let (a, b) = (s.points().nth(3).unwrap(), truth.points().nth(3).unwrap());
        let err = (a[0] - b[0]).hypot(a[1] - b[1]);
        assert!(err < 3.0, "filled {err} px from the truth");
        assert_eq!(t.quality().filled, 1);
        assert!(t.quality().ok);
    }

    #[test]
    fn a_stray_detection_is_rejected_and_replaced() {
        let mut t = Tracker::new(&manifold(), cfg()).unwrap();
        let truth = arm(1.0, 0.4);
        let mut o = obs(0.0, &truth, &[]);
        o.keypoints_px[2] = Some([100.0, 100.0]); // a swap or a stray blob
        let s = t.update(&o).unwrap();
        let (a, b) = (s.points().nth(2).unwrap(), truth.points().nth(2).unwrap());
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 5.0, "{a:?} vs {b:?}");
        assert_eq!(t.quality().rejected, 1);
    }

    #[test]
    fn a_jump_is_gated_and_too_few_keypoints_lose_the_frame() {
        let mut t = Tracker::new(&manifold(), cfg()).unwrap();
        let truth = arm(1.0, 0.4);
        t.update(&obs(0.0, &truth, &[])).unwrap();
        let mut o = obs(0.1, &truth, &[]);
        let p = o.keypoints_px[1].unwrap();
        o.keypoints_px[1] = Some([p[0] + 80.0, p[1]]);
        t.update(&o).unwrap();
        assert_eq!(t.quality().rejected, 1);
        assert!(t.update(&obs(0.2, &truth, &[0, 1, 2])).is_none());
        assert!(!t.quality().ok);
        // NaN from a detector counts as not seen.
        let mut o = obs(0.3, &truth, &[]);
        o.keypoints_px[0] = Some([f64::NAN, 1.0]);
        assert!(t.update(&o).is_some());
        assert_eq!(t.quality().detected, 3);
    }

    /// The arm stops while its tip is hidden, so the tip coasts off its
    /// truth until the frame is lost; then it is seen again, and hidden
    /// again. Each later coast holds it where it was last seen: the
    /// velocity is not taken from the drifted points across the lost
    /// frame (which sent every coast back the other way and half as far
    /// again as the last).
    #[test]
    fn a_lost_frame_forgets_the_motion_of_a_coasted_keypoint() {
        let cfg = TrackerConfig {
            max_fill_spread_px: 1e-9, // the tip is never filled: it coasts
            ..cfg()
        };
        let mut t = Tracker::new(&manifold(), cfg).unwrap();
        let dt = 0.1;
        t.update(&obs(0.0, &arm(1.0, 0.4), &[])).unwrap();
        let still = arm(1.05, 0.4);
        t.update(&obs(dt, &still, &[])).unwrap();
        let tip_error = |s: &ImageState| {
            let (a, b) = (s.points().nth(3).unwrap(), still.points().nth(3).unwrap());
            (a[0] - b[0]).hypot(a[1] - b[1])
        };
        let mut frame = 2;
        let mut next = |t: &mut Tracker, hide: &[usize]| {
            frame += 1;
            t.update(&obs(dt * f64::from(frame), &still, hide))
        };
        let first: Vec<f64> = (0..3)
            .map(|_| tip_error(&next(&mut t, &[3]).expect("coasts")))
            .collect();
        assert!(first[2] > 20.0, "the first coast drifts: {first:?}");
        for cycle in 0..4 {
            assert!(next(&mut t, &[3]).is_none(), "coasted past its limit");
            assert!(tip_error(&next(&mut t, &[]).expect("seen")) < 1e-9);
            for k in 0..3 {
                let e = tip_error(&next(&mut t, &[3]).expect("coasts"));
                assert!(e < 1e-9, "cycle {cycle}, coast {k}: {e:.1} px off");
            }
        }
    }

    #[test]
    fn bad_settings_and_manifolds_are_refused() {
        assert!(Tracker::new(&[], cfg()).is_err());
        let mixed = vec![
            arm(1.0, 0.0),
            ImageState::new(&[[0.0, 0.0], [1.0, 1.0]]).unwrap(),
        ];
        assert!(Tracker::new(&mixed, cfg()).is_err());
        let bad = TrackerConfig {
            alpha: 0.0,
            ..cfg()
        };
        assert!(Tracker::new(&manifold(), bad).is_err());
    }
}
