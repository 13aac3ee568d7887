//! [`SoftArmJudge`]: the soft arm's true shape against solid obstacle
//! bodies and the table, checked at every physics step of a run
//! ([`SoftArm::watch`](super::SoftArm::watch)). **Benchmarks and scoring
//! only**: the planner and the servo never see it.
//!
//! The tube is a capsule per piece of its simulated axis (the mount, each
//! hinge, the tip), of the tube's radius where that piece starts (the
//! larger end: the tube tapers towards the tip, so the capsules hold it).
//! Obstacles are the Panda judge's [`Body`]: convex solids, for example the
//! slice of the viewing cone an image-space outline shows the camera
//! ([`Body::from_outline`]). Distances come from parry3d's GJK on `f64`.

use nalgebra::{Isometry3, Point3};
use parry3d_f64::shape::Capsule;

use crate::panda::judge::Body;

/// The tube's smallest distance to the obstacles and the table at one
/// instant.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeClearance {
    /// Metres; 0 when touching or inside; infinite with nothing around.
    pub distance_m: f64,
    /// The closest piece of the tube, 0 at the mount.
    pub piece: usize,
    /// The closest obstacle, or "table".
    pub body: String,
}

impl TubeClearance {
    fn none() -> Self {
        Self {
            distance_m: f64::INFINITY,
            piece: 0,
            body: String::new(),
        }
    }
}

/// Where and when a watched run first touched something.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeContact {
    /// Simulated time of the physics step, s.
    pub t_secs: f64,
    /// The piece of the tube that touched, 0 at the mount.
    pub piece: usize,
    /// What it touched (an obstacle's name, or "table").
    pub body: String,
}

/// What a judge saw over the physics steps it watched.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeWatch {
    /// The first contact, if any (watching goes on after it).
    pub contact: Option<TubeContact>,
    /// The smallest clearance seen.
    pub min_clearance: TubeClearance,
    /// Physics steps checked.
    pub checks: usize,
}

impl TubeWatch {
    pub(super) fn new() -> Self {
        Self {
            contact: None,
            min_clearance: TubeClearance::none(),
            checks: 0,
        }
    }

    /// Takes one step's clearance at `t_secs`.
    pub(super) fn record(&mut self, t_secs: f64, c: TubeClearance) {
        self.checks += 1;
        if c.distance_m <= 0.0 && self.contact.is_none() {
            self.contact = Some(TubeContact {
                t_secs,
                piece: c.piece,
                body: c.body.clone(),
            });
        }
        if c.distance_m < self.min_clearance.distance_m {
            self.min_clearance = c;
        }
    }
}

/// The soft arm's 3-D judge. See the [module docs](self).
#[derive(Debug, Clone)]
pub struct SoftArmJudge {
    bodies: Vec<Body>,
    table_z_m: Option<f64>,
}

impl SoftArmJudge {
    /// A judge of `bodies` and, when given, the table top at `table_z_m`.
    pub fn new(bodies: Vec<Body>, table_z_m: Option<f64>) -> Self {
        Self { bodies, table_z_m }
    }

    /// The obstacle bodies.
    pub fn bodies(&self) -> &[Body] {
        &self.bodies
    }

    /// The clearance of a tube along `axis_m` (points from the mount to
    /// the tip), piece `i` from `axis_m[i]` to `axis_m[i + 1]` of radius
    /// `radii_m[i]`. A missing radius counts as the last one given (none
    /// at all: a bare line).
    pub fn clearance(&self, axis_m: &[[f64; 3]], radii_m: &[f64]) -> TubeClearance {
        let mut best = TubeClearance::none();
        let identity = Isometry3::identity();
        for (i, w) in axis_m.windows(2).enumerate() {
            let r = radii_m
                .get(i)
                .or_else(|| radii_m.last())
                .copied()
                .unwrap_or(0.0);
            let (a, b) = (Point3::from(w[0]), Point3::from(w[1]));
            let capsule = Capsule::new(a, b, r);
            let mut consider = |d: f64, body: &str| {
                if d < best.distance_m {
                    best = TubeClearance {
                        distance_m: d.max(0.0),
                        piece: i,
                        body: body.to_owned(),
                    };
                }
            };
            for body in &self.bodies {
                consider(body.distance_to(&identity, &capsule), body.name());
            }
            if let Some(z) = self.table_z_m {
                // A capsule's lowest point is an end's, less its radius.
                consider(a.z.min(b.z) - r - z, "table");
            }
        }
        best
    }
}
