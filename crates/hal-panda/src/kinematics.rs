//! Franka Emika Panda forward kinematics (Craig's modified DH parameters,
//! as published by Franka Emika) and joint limits.

use nalgebra::{Matrix4, Point3, Vector3};

/// Number of arm joints.
pub const N_JOINTS: usize = 7;

/// Number of frames in the chain: 0 = base, 1..=7 = joint frames, 8 = flange.
pub const N_FRAMES: usize = 9;

/// Modified DH rows `(a_m, d_m, alpha_rad)` for joints 1..7 and the flange.
const MDH: [(f64, f64, f64); 8] = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.316, std::f64::consts::FRAC_PI_2),
    (0.0825, 0.0, std::f64::consts::FRAC_PI_2),
    (-0.0825, 0.384, -std::f64::consts::FRAC_PI_2),
    (0.0, 0.0, std::f64::consts::FRAC_PI_2),
    (0.088, 0.0, std::f64::consts::FRAC_PI_2),
    (0.0, 0.107, 0.0),
];

/// Lower joint limits, rad.
pub const Q_MIN_RAD: [f64; N_JOINTS] = [
    -2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973,
];
/// Upper joint limits, rad.
pub const Q_MAX_RAD: [f64; N_JOINTS] = [2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973];
/// Joint velocity limits, rad/s.
pub const QDOT_MAX_RAD_S: [f64; N_JOINTS] =
    [2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100];
/// Joint acceleration limits of libfranka's rate limiter, rad/s^2.
pub const QDDOT_MAX_RAD_S2: [f64; N_JOINTS] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
/// Joint jerk limits of libfranka's rate limiter, rad/s^3.
pub const QDDDOT_MAX_RAD_S3: [f64; N_JOINTS] =
    [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10_000.0, 10_000.0];

/// Franka's velocity, acceleration and jerk limits of `joints` (0-based).
///
/// # Panics
/// When a joint index is 7 or more (callers validate them first).
pub fn franka_limits(joints: &[usize]) -> kspace_types::JointLimits {
    kspace_types::JointLimits::new(
        joints.iter().map(|&j| QDOT_MAX_RAD_S[j]).collect(),
        joints.iter().map(|&j| QDDOT_MAX_RAD_S2[j]).collect(),
        joints.iter().map(|&j| QDDDOT_MAX_RAD_S3[j]).collect(),
    )
    .expect("Franka's published limits are positive and finite")
}

fn mdh(a: f64, d: f64, alpha: f64, theta: f64) -> Matrix4<f64> {
    let (sa, ca) = alpha.sin_cos();
    let (st, ct) = theta.sin_cos();
    // RotX(alpha) * TransX(a) * RotZ(theta) * TransZ(d)
    Matrix4::new(
        ct,
        -st,
        0.0,
        a,
        st * ca,
        ct * ca,
        -sa,
        -d * sa,
        st * sa,
        ct * sa,
        ca,
        d * ca,
        0.0,
        0.0,
        0.0,
        1.0,
    )
}

/// The pose of every frame of the chain in the base (world) frame:
/// index 0 is the base, 1..=7 the joint frames, 8 the flange.
pub fn frames_in_world(q_rad: &[f64; N_JOINTS]) -> [Matrix4<f64>; N_FRAMES] {
    let mut frames = [Matrix4::identity(); N_FRAMES];
    let mut t = Matrix4::identity();
    for (i, &(a, d, alpha)) in MDH.iter().enumerate() {
        let theta = if i < N_JOINTS { q_rad[i] } else { 0.0 };
        t *= mdh(a, d, alpha, theta);
        frames[i + 1] = t;
    }
    frames
}

/// A point given in frame `link` (0..=8), expressed in the world frame.
///
/// # Panics
/// When `link >= N_FRAMES`.
pub fn point_in_world(
    frames: &[Matrix4<f64>; N_FRAMES],
    link: usize,
    offset_m: [f64; 3],
) -> Point3<f64> {
    let p = frames[link] * Vector3::from(offset_m).push(1.0);
    Point3::new(p.x, p.y, p.z)
}

/// True when every joint is within its position limits.
pub fn within_limits(q_rad: &[f64; N_JOINTS]) -> bool {
    q_rad
        .iter()
        .zip(Q_MIN_RAD.iter().zip(&Q_MAX_RAD))
        .all(|(q, (lo, hi))| (*lo..=*hi).contains(q))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flange(q: [f64; 7]) -> Point3<f64> {
        point_in_world(&frames_in_world(&q), 8, [0.0; 3])
    }

    fn close(p: Point3<f64>, expected: [f64; 3], tol: f64) -> bool {
        (p - Point3::from(expected)).norm() < tol
    }

    #[test]
    fn zero_pose_flange_is_at_published_position() {
        // All joints at zero: the flange sits 0.088 m forward and
        // 0.333 + 0.316 + 0.384 - 0.107 = 0.926 m up.
        assert!(close(flange([0.0; 7]), [0.088, 0.0, 0.926], 1e-9));
    }

    #[test]
    fn ready_pose_flange_matches_franka() {
        // Franka's "ready" pose; the flange is at about (0.307, 0, 0.590)
        // (the hand's 0.1034 m then puts the end effector near z = 0.487).
        use std::f64::consts::PI;
        let q = [
            0.0,
            -PI / 4.0,
            0.0,
            -3.0 * PI / 4.0,
            0.0,
            PI / 2.0,
            PI / 4.0,
        ];
        assert!(
            close(flange(q), [0.3069, 0.0, 0.5903], 1e-3),
            "{:?}",
            flange(q)
        );
    }

    #[test]
    fn joint_one_rotates_about_vertical() {
        let q = [std::f64::consts::FRAC_PI_2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(close(flange(q), [0.0, 0.088, 0.926], 1e-9));
    }

    #[test]
    fn planar_joints_keep_the_arm_in_the_xz_plane() {
        let q = [0.0, 0.7, 0.0, -1.9, 0.0, 2.1, 0.785];
        let frames = frames_in_world(&q);
        for (link, f) in frames.iter().enumerate() {
            assert!(f[(1, 3)].abs() < 1e-12, "frame {link} left the plane");
        }
    }

    #[test]
    fn limits_are_checked() {
        assert!(!within_limits(&[0.0; 7]), "joint 4 must be negative");
        assert!(within_limits(&[0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0]));
    }
}
