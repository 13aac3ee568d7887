//! The simulator's 3-D ground-truth judge: the Panda's real link shapes
//! against solid obstacle bodies and the table, checked continuously
//! along every 1 kHz tick of a run. **Benchmarks and scoring only**: the
//! planner and the servo never see it.
//!
//! * The arm is the convex hulls of franka-description's meshes (links
//!   0-7, the hand, the two fingers), placed by [`kinematics`].
//! * An image-space obstacle becomes a [`Body`] in the world: the solid
//!   that projects onto its outline, between two depths in front of the
//!   camera ([`Body::from_outline`]), so the planner sees exactly its image
//!   region. Concave outlines come as several convex pieces.
//! * The table is the half-space below `table_z_m` (links 0 and 1 stand on
//!   it and are exempt).
//!
//! # Behaviour
//! [`Judge::sweep`] is conservative advancement: after a check at
//! clearance `d`, no point of the arm can reach an obstacle before the
//! joints have moved by `sum_j |dq_j| * reach_j >= d`, where `reach_j`
//! bounds how far any point of the links after joint `j` lies from its
//! axis. Between the configurations of the trail the joints are taken to
//! move linearly (one tick, 1 ms apart). A contact between two checks is
//! therefore never missed; it is located to a thousandth of a tick.
//! Distances come from parry3d's GJK on `f64`.

use std::sync::OnceLock;

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion};
use parry3d_f64::bounding_volume::Aabb;
use parry3d_f64::query::{self, PointQuery, Ray, RayCast};
use parry3d_f64::shape::{ConvexPolyhedron, HalfSpace, Shape, TriMesh};

use kspace_types::CameraModel;

use hal_panda::kinematics::{self, N_FRAMES, N_JOINTS};

/// What can go wrong building a judge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum JudgeError {
    /// An outline or depth range that makes no solid.
    #[error("obstacle {name:?}: {reason}")]
    BadBody {
        /// The obstacle.
        name: String,
        /// Why.
        reason: String,
    },
    /// The built-in meshes could not be read (a broken build).
    #[error("the arm's meshes: {0}")]
    Meshes(String),
}

/// One rigid piece of the arm: a convex hull on a frame of the chain.
#[derive(Debug, Clone)]
struct Part {
    name: String,
    frame: usize,
    offset: Isometry3<f64>,
    hull: ConvexPolyhedron,
    /// The mesh itself, for exact distances near contact.
    mesh: TriMesh,
    /// Bounding sphere in the frame's coordinates.
    centre: Point3<f64>,
    radius_m: f64,
    /// Farthest hull point from the frame's origin.
    far_m: f64,
}

/// The arm's parts and, per joint, how far a point moved by it can lie
/// from its axis.
#[derive(Debug)]
struct ArmShape {
    parts: Vec<Part>,
    reach_m: [f64; N_JOINTS],
}

fn isometry(m: &Matrix4<f64>) -> Isometry3<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), rot)
}

fn arm_shape() -> Result<&'static ArmShape, JudgeError> {
    static SHAPE: OnceLock<Result<ArmShape, JudgeError>> = OnceLock::new();
    SHAPE
        .get_or_init(build_arm_shape)
        .as_ref()
        .map_err(Clone::clone)
}

fn build_arm_shape() -> Result<ArmShape, JudgeError> {
    let meshes =
        crate::panda::render::arm_meshes().map_err(|e| JudgeError::Meshes(e.to_string()))?;
    let mut parts = Vec::new();
    for m in meshes {
        let offset = isometry(&m.offset);
        // Hull points in the mesh's own frame; the offset places them.
        let points: Vec<Point3<f64>> = m.tris.iter().flatten().copied().collect();
        let hull = ConvexPolyhedron::from_convex_hull(&points)
            .ok_or_else(|| JudgeError::Meshes(format!("{} has no convex hull", m.name)))?;
        let indices: Vec<[u32; 3]> = (0..m.tris.len() as u32)
            .map(|t| [3 * t, 3 * t + 1, 3 * t + 2])
            .collect();
        let mesh = TriMesh::new(points.clone(), indices)
            .map_err(|e| JudgeError::Meshes(format!("{}: {e:?}", m.name)))?;
        let in_frame: Vec<Point3<f64>> = hull.points().iter().map(|p| offset * p).collect();
        let (lo, hi) = in_frame.iter().fold(
            (
                Point3::from([f64::INFINITY; 3]),
                Point3::from([f64::NEG_INFINITY; 3]),
            ),
            |(lo, hi), p| (lo.inf(p), hi.sup(p)),
        );
        let centre = nalgebra::center(&lo, &hi);
        let radius_m = in_frame
            .iter()
            .map(|p| (p - centre).norm())
            .fold(0.0, f64::max);
        let far_m = in_frame.iter().map(|p| p.coords.norm()).fold(0.0, f64::max);
        parts.push(Part {
            name: m.name,
            frame: m.frame,
            offset,
            hull,
            mesh,
            centre,
            radius_m,
            far_m,
        });
    }
    // Distances between consecutive frame origins do not depend on the
    // joint angles (modified DH), so read them at zero.
    let frames = kinematics::frames_in_world(&[0.0; N_JOINTS]);
    let origin = |f: usize| frames[f].fixed_view::<3, 1>(0, 3).into_owned();
    let hop: Vec<f64> = (0..N_FRAMES - 1)
        .map(|f| (origin(f + 1) - origin(f)).norm())
        .collect();
    let mut reach_m = [0.0; N_JOINTS];
    for (j, reach) in reach_m.iter_mut().enumerate() {
        // Joint j turns frame j + 1 about its z axis.
        let axis_frame = j + 1;
        *reach = parts
            .iter()
            .filter(|p| p.frame >= axis_frame)
            .map(|p| hop[axis_frame..p.frame].iter().sum::<f64>() + p.far_m)
            .fold(0.0, f64::max);
    }
    Ok(ArmShape { parts, reach_m })
}

/// A solid obstacle in the simulator's world.
#[derive(Debug, Clone)]
pub struct Body {
    name: String,
    hull: ConvexPolyhedron,
    aabb: Aabb,
}

impl Body {
    /// The solid that `camera` sees as the convex outline `outline_px`,
    /// between depths `depth_m[0] < depth_m[1]` along the optical axis (a
    /// slice of the viewing cone: its image is exactly the outline).
    ///
    /// # Errors
    /// [`JudgeError::BadBody`] for fewer than three corners, non-finite
    /// values, corners that enclose no area, or a bad depth range.
    pub fn from_outline(
        camera: &CameraModel,
        name: &str,
        outline_px: &[[f64; 2]],
        depth_m: [f64; 2],
    ) -> Result<Self, JudgeError> {
        let bad = |reason: String| JudgeError::BadBody {
            name: name.to_owned(),
            reason,
        };
        if outline_px.len() < 3 {
            return Err(bad(format!("{} corners, need 3", outline_px.len())));
        }
        if outline_px.iter().flatten().any(|v| !v.is_finite()) {
            return Err(bad("a corner is not finite".into()));
        }
        let n = outline_px.len();
        let area2: f64 = (0..n)
            .map(|i| {
                let (a, b) = (outline_px[i], outline_px[(i + 1) % n]);
                a[0] * b[1] - a[1] * b[0]
            })
            .sum();
        if area2.abs() < 1e-9 {
            return Err(bad("its corners enclose no area".into()));
        }
        if !(depth_m[0] > 0.0 && depth_m[1] > depth_m[0] && depth_m[1].is_finite()) {
            return Err(bad(format!(
                "depths {depth_m:?} m: need 0 < near < far, finite"
            )));
        }
        let points: Vec<Point3<f64>> = depth_m
            .iter()
            .flat_map(|&d| outline_px.iter().map(move |&px| camera.back_project(px, d)))
            .collect();
        Self::from_points(name, &points)
    }

    /// The convex hull of world points (metres).
    ///
    /// # Errors
    /// [`JudgeError::BadBody`] when they span no volume.
    pub fn from_points(name: &str, points: &[Point3<f64>]) -> Result<Self, JudgeError> {
        let hull =
            ConvexPolyhedron::from_convex_hull(points).ok_or_else(|| JudgeError::BadBody {
                name: name.to_owned(),
                reason: "its corners span no volume".into(),
            })?;
        let aabb = hull.compute_local_aabb();
        Ok(Self {
            name: name.to_owned(),
            hull,
            aabb,
        })
    }

    /// Its name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The distance from `shape` at `pose` (in the world) to it, metres:
    /// 0 when they touch or overlap.
    pub fn distance_to(&self, pose: &Isometry3<f64>, shape: &dyn Shape) -> f64 {
        // Convex shapes: GJK always answers; a refusal would be a parry
        // bug, judged as touching (never as clear).
        query::distance(pose, shape, &Isometry3::identity(), &self.hull).unwrap_or(0.0)
    }

    /// Whether it hides `point` from an eye at `eye`: the sight line
    /// enters the solid more than `tolerance_m` before reaching the point
    /// (a point inside it is hidden too).
    pub fn hides(&self, eye: &Point3<f64>, point: &Point3<f64>, tolerance_m: f64) -> bool {
        let d = point - eye;
        let dist = d.norm();
        if dist <= tolerance_m {
            return false;
        }
        let ray = Ray::new(*eye, d / dist);
        self.hull
            .cast_local_ray(&ray, dist - tolerance_m, true)
            .is_some()
    }
}

/// The arm's smallest distance to the obstacles and the table at one
/// configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct Clearance {
    /// Metres; 0 when touching or inside; infinite with nothing around.
    pub distance_m: f64,
    /// The closest part of the arm ("link5", "hand", ...).
    pub part: String,
    /// The closest obstacle, or "table".
    pub body: String,
}

/// Where a sweep first touched something.
#[derive(Debug, Clone, PartialEq)]
pub struct Contact {
    /// Position along the trail: index, with the fraction between two
    /// configurations.
    pub at: f64,
    /// The part of the arm that touched.
    pub part: String,
    /// What it touched (an obstacle's name, or "table").
    pub body: String,
}

/// The result of judging a trail of configurations.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    /// The first contact, if any (the sweep stops there).
    pub contact: Option<Contact>,
    /// The smallest clearance of the configurations it checked, metres
    /// (the checks crowd where the arm comes close, so this is the run's
    /// minimum to within a fraction of the clearance).
    pub min_clearance: Clearance,
    /// The clearance at the trail's last configuration (pass it to the
    /// next sweep, which starts there).
    pub end_clearance_m: f64,
    /// Distance checks made.
    pub checks: usize,
}

/// The 3-D judge. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct Judge {
    arm: &'static ArmShape,
    bodies: Vec<Body>,
    table_z_m: Option<f64>,
}

/// Below this hull distance the mesh's own distance is computed, metres
/// (above it the hull's, a lower bound, is exact enough).
const MESH_BELOW_M: f64 = 0.05;

/// Frames whose parts stand on the table (the base and the first link).
const ON_TABLE: usize = 2;

impl Judge {
    /// A judge of `bodies` and, when given, the table top at `table_z_m`.
    ///
    /// # Errors
    /// [`JudgeError::Meshes`] when the built-in meshes are broken.
    pub fn new(bodies: Vec<Body>, table_z_m: Option<f64>) -> Result<Self, JudgeError> {
        Ok(Self {
            arm: arm_shape()?,
            bodies,
            table_z_m,
        })
    }

    /// The obstacles.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// How far a point moved by joint `j` (0-based) can lie from its axis,
    /// metres.
    pub fn reach_m(&self) -> &[f64; N_JOINTS] {
        &self.arm.reach_m
    }

    /// The clearance at configuration `q_rad` (all seven joints).
    pub fn clearance(&self, q_rad: &[f64; N_JOINTS]) -> Clearance {
        let frames = kinematics::frames_in_world(q_rad);
        let mut best = Clearance {
            distance_m: f64::INFINITY,
            part: String::new(),
            body: String::new(),
        };
        let identity = Isometry3::identity();
        for part in &self.arm.parts {
            let pose = isometry(&frames[part.frame]) * part.offset;
            let centre = isometry(&frames[part.frame]) * part.centre;
            let mut consider = |lower: f64, shape: &dyn Shape, at: &Isometry3<f64>, body: &str| {
                if lower >= best.distance_m {
                    return;
                }
                // Convex shapes: GJK always answers; a refusal would be a
                // parry bug, judged as touching (never as clear). The hull
                // holds the mesh, so its distance is a lower bound; near
                // contact the mesh's own surface decides.
                let mut d = query::distance(&pose, &part.hull, at, shape).unwrap_or(0.0);
                if d < MESH_BELOW_M && d < best.distance_m {
                    d = query::distance(&pose, &part.mesh, at, shape).unwrap_or(0.0);
                }
                if d < best.distance_m {
                    best = Clearance {
                        distance_m: d,
                        part: part.name.clone(),
                        body: body.to_owned(),
                    };
                }
            };
            for body in &self.bodies {
                let lower = body.aabb.distance_to_local_point(&centre, true) - part.radius_m;
                consider(lower, &body.hull, &identity, &body.name);
            }
            if let Some(z) = self.table_z_m
                && part.frame >= ON_TABLE
            {
                let lower = centre.z - z - part.radius_m;
                let table = HalfSpace::new(nalgebra::Vector3::z_axis());
                let at = Isometry3::translation(0.0, 0.0, z);
                consider(lower, &table, &at, "table");
            }
        }
        best
    }

    /// Judges the motion through `trail` (configurations 1 ms apart, the
    /// first one already judged at `start_clearance_m`, or judged here
    /// when `None`). Stops at the first contact.
    pub fn sweep(&self, trail: &[[f64; N_JOINTS]], start_clearance_m: Option<f64>) -> Sweep {
        let mut s = SweepState {
            judge: self,
            trail,
            cum: Vec::with_capacity(trail.len()),
            min: Clearance {
                distance_m: f64::INFINITY,
                part: String::new(),
                body: String::new(),
            },
            checks: 0,
        };
        let mut acc = 0.0;
        s.cum.push(0.0);
        for w in trail.windows(2) {
            acc += self.bound(&w[0], &w[1]);
            s.cum.push(acc);
        }
        let Some(first) = trail.first() else {
            return s.finish(None, f64::INFINITY);
        };
        let d0 = match start_clearance_m {
            Some(d) => d,
            None => s.check(first),
        };
        if d0 <= 0.0 {
            let c = s.contact_at(0.0);
            return s.finish(Some(c), 0.0);
        }
        let (mut c, mut dc) = (0usize, d0);
        for i in 1..trail.len() {
            if s.cum[i] - s.cum[c] < dc && i + 1 < trail.len() {
                continue;
            }
            let di = s.check(&trail[i]);
            if let Err(at) = s.bisect(c as f64, dc, i as f64, di) {
                let contact = s.contact_at(at);
                return s.finish(Some(contact), 0.0);
            }
            (c, dc) = (i, di);
        }
        s.finish(None, dc)
    }

    /// A bound on how far any point of the arm moves between two
    /// configurations joined by a straight line in joint space.
    fn bound(&self, a: &[f64; N_JOINTS], b: &[f64; N_JOINTS]) -> f64 {
        a.iter()
            .zip(b)
            .zip(&self.arm.reach_m)
            .map(|((x, y), r)| (y - x).abs() * r)
            .sum()
    }
}

struct SweepState<'a> {
    judge: &'a Judge,
    trail: &'a [[f64; N_JOINTS]],
    cum: Vec<f64>,
    min: Clearance,
    checks: usize,
}

/// Bisection stops below this many ticks.
const RESOLUTION_TICKS: f64 = 1e-3;

impl SweepState<'_> {
    fn config_at(&self, t: f64) -> [f64; N_JOINTS] {
        let i = (t.floor() as usize).min(self.trail.len() - 1);
        let f = t - i as f64;
        if f <= 0.0 || i + 1 >= self.trail.len() {
            return self.trail[i];
        }
        std::array::from_fn(|j| self.trail[i][j] + f * (self.trail[i + 1][j] - self.trail[i][j]))
    }

    fn cum_at(&self, t: f64) -> f64 {
        let i = (t.floor() as usize).min(self.cum.len() - 1);
        let f = t - i as f64;
        if f <= 0.0 || i + 1 >= self.cum.len() {
            return self.cum[i];
        }
        self.cum[i] + f * (self.cum[i + 1] - self.cum[i])
    }

    fn check(&mut self, q: &[f64; N_JOINTS]) -> f64 {
        self.checks += 1;
        let c = self.judge.clearance(q);
        let d = c.distance_m;
        if d < self.min.distance_m {
            self.min = c;
        }
        d
    }

    /// `Err(t)`: the first contact between `t0` (clear by `d0`) and `t1`.
    fn bisect(&mut self, t0: f64, d0: f64, t1: f64, d1: f64) -> Result<(), f64> {
        let moved = self.cum_at(t1) - self.cum_at(t0);
        if d1 > 0.0 && moved < d0 + d1 {
            // Every point stays clear of the far end or of the near end.
            return Ok(());
        }
        if t1 - t0 < RESOLUTION_TICKS {
            return if d1 > 0.0 { Ok(()) } else { Err(t1) };
        }
        let tm = 0.5 * (t0 + t1);
        let dm = self.check(&self.config_at(tm));
        if dm <= 0.0 {
            self.bisect(t0, d0, tm, dm)?;
            return Err(tm);
        }
        self.bisect(t0, d0, tm, dm)?;
        self.bisect(tm, dm, t1, d1)
    }

    fn contact_at(&self, at: f64) -> Contact {
        let c = self.judge.clearance(&self.config_at(at));
        Contact {
            at,
            part: c.part,
            body: c.body,
        }
    }

    fn finish(self, contact: Option<Contact>, end_clearance_m: f64) -> Sweep {
        let mut min = self.min;
        if contact.is_some() {
            min.distance_m = 0.0;
        }
        Sweep {
            contact,
            min_clearance: min,
            end_clearance_m,
            checks: self.checks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::panda::default_camera;

    const HOME: [f64; N_JOINTS] = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, std::f64::consts::FRAC_PI_4];

    fn board(camera: &CameraModel, x_px: [f64; 2], y_px: [f64; 2]) -> Body {
        Body::from_outline(
            camera,
            "board",
            &[
                [x_px[0], y_px[0]],
                [x_px[1], y_px[0]],
                [x_px[1], y_px[1]],
                [x_px[0], y_px[1]],
            ],
            [1.45, 2.05],
        )
        .expect("a box")
    }

    fn tool_tip_px(q: &[f64; N_JOINTS]) -> [f64; 2] {
        let frames = kinematics::frames_in_world(q);
        default_camera()
            .project(&kinematics::point_in_world(&frames, 8, [0.0, 0.0, 0.1034]))
            .expect("in view")
    }

    #[test]
    fn the_arm_has_eleven_hulls_and_sane_reaches() {
        let judge = Judge::new(vec![], None).expect("meshes");
        assert_eq!(judge.arm.parts.len(), 11);
        let r = judge.reach_m();
        // Joint 2 moves everything from the shoulder to the fingers
        // (about 1.1 m); reaches shrink along the chain.
        assert!(r[1] > 1.0 && r[1] < 1.5, "{r:?}");
        assert!(r.windows(2).all(|w| w[0] >= w[1] - 1e-12), "{r:?}");
        assert!(r[6] > 0.1 && r[6] < 0.4, "{r:?}");
        // Nothing around: infinitely clear.
        assert!(judge.clearance(&HOME).distance_m.is_infinite());
    }

    #[test]
    fn a_body_projects_onto_its_outline_and_clearance_is_metric() {
        let cam = default_camera();
        let b = board(&cam, [100.0, 140.0], [50.0, 90.0]);
        for p in b.hull.points() {
            let px = cam.project(p).expect("in front");
            assert!(px[0] > 100.0 - 1e-6 && px[0] < 140.0 + 1e-6, "{px:?}");
            assert!(px[1] > 50.0 - 1e-6 && px[1] < 90.0 + 1e-6, "{px:?}");
        }
        // A board below the tool tip: some centimetres away from the
        // fingers, and touching once it covers the tip.
        let tip = tool_tip_px(&HOME);
        let below = board(
            &cam,
            [tip[0] - 20.0, tip[0] + 20.0],
            [tip[1] + 60.0, tip[1] + 80.0],
        );
        let judge = Judge::new(vec![below], None).expect("meshes");
        let c = judge.clearance(&HOME);
        assert!(c.distance_m > 0.05 && c.distance_m < 0.25, "{c:?}");
        assert!(c.part.contains("finger"), "{c:?}");
        let over = board(
            &cam,
            [tip[0] - 20.0, tip[0] + 20.0],
            [tip[1] - 5.0, tip[1] + 5.0],
        );
        let judge = Judge::new(vec![over], None).expect("meshes");
        assert_eq!(judge.clearance(&HOME).distance_m, 0.0);
        assert!(
            Body::from_outline(
                &cam,
                "flat",
                &[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]],
                [1.0, 2.0]
            )
            .is_err()
        );
        assert!(
            Body::from_outline(
                &cam,
                "deep",
                &[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]],
                [2.0, 1.0]
            )
            .is_err()
        );
    }

    #[test]
    fn the_table_is_judged_and_the_base_stands_on_it() {
        let judge = Judge::new(vec![], Some(0.0)).expect("meshes");
        let c = judge.clearance(&HOME);
        assert!(c.distance_m > 0.05, "{c:?}");
        // Joint 2 far forward and the elbow bent: the hand goes under the
        // table top.
        let mut down = HOME;
        down[1] = 1.5;
        down[3] = -1.0;
        down[5] = 1.5;
        let c = judge.clearance(&down);
        assert_eq!(c.distance_m, 0.0, "{c:?}");
    }

    /// A thin board that the tool passes through between two control
    /// steps (100 ticks) while both steps are clear of it: a once-per-step
    /// judge misses it, the sweep finds it.
    #[test]
    fn a_contact_between_two_control_steps_is_caught() {
        let cam = default_camera();
        let (mut a, mut b) = (HOME, HOME);
        a[5] = 1.6;
        b[5] = 2.4;
        let (ta, tb) = (tool_tip_px(&a), tool_tip_px(&b));
        let mid = tool_tip_px(&std::array::from_fn(|j| 0.5 * (a[j] + b[j])));
        // A 6 px board across the tip's path at its midpoint, short enough
        // to leave both ends clear.
        let dir = [tb[0] - ta[0], tb[1] - ta[1]];
        let len = dir[0].hypot(dir[1]);
        let (u, n) = ([dir[0] / len, dir[1] / len], [-dir[1] / len, dir[0] / len]);
        let corner = |s: f64, t: f64| [mid[0] + s * u[0] + t * n[0], mid[1] + s * u[1] + t * n[1]];
        let outline = [
            corner(-3.0, -8.0),
            corner(3.0, -8.0),
            corner(3.0, 8.0),
            corner(-3.0, 8.0),
        ];
        let body = Body::from_outline(&cam, "thin board", &outline, [1.45, 2.05]).expect("a box");
        let judge = Judge::new(vec![body], Some(0.0)).expect("meshes");
        assert!(judge.clearance(&a).distance_m > 0.0, "start clear");
        assert!(judge.clearance(&b).distance_m > 0.0, "end clear");
        let trail: Vec<[f64; N_JOINTS]> = (0..=100)
            .map(|k| std::array::from_fn(|j| a[j] + f64::from(k) / 100.0 * (b[j] - a[j])))
            .collect();
        let sweep = judge.sweep(&trail, None);
        let contact = sweep.contact.expect("the sweep finds the contact");
        assert_eq!(contact.body, "thin board");
        assert!(contact.at > 10.0 && contact.at < 90.0, "{contact:?}");
        assert!(sweep.checks < 100, "{} checks", sweep.checks);
        // Only the two ends, as a once-per-step judge has them: the motion
        // between is still judged.
        let ends = judge
            .sweep(&[a, b], None)
            .contact
            .expect("found between the ends");
        assert!(
            (ends.at - contact.at / 100.0).abs() < 0.02,
            "{ends:?} vs {contact:?}"
        );
        // Starting where the judge says clear of it, a shorter sweep that
        // stops short of the board is clear, with a positive minimum.
        let clear = judge.sweep(&trail[..5], None);
        assert!(clear.contact.is_none(), "{clear:?}");
        assert!(clear.min_clearance.distance_m > 0.0);
        assert!(clear.end_clearance_m >= clear.min_clearance.distance_m);
    }
}
