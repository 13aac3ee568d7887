//! The rendered camera draws the arm where the kinematics put it, hides
//! what a box in front covers, and is deterministic.

#![allow(clippy::unwrap_used)]

use kspace_sim::panda::render::{RenderConfig, Renderer, WorldBox};
use kspace_sim::panda::{SimConfig, SimPanda, default_camera};
use kspace_types::KeypointCamera;

fn quiet() -> RenderConfig {
    RenderConfig {
        noise_levels: 0.0,
        lighting_jitter: 0.0,
        ..RenderConfig::default()
    }
}

/// The background's colour at row `y` (see the renderer).
fn background(y: u32) -> [f64; 3] {
    let f = f64::from(y) / 480.0;
    [150.0 - 40.0 * f, 160.0 - 40.0 * f, 175.0 - 30.0 * f]
}

#[test]
fn the_arm_is_drawn_over_every_keypoint_and_a_box_hides_it() {
    let sim = SimPanda::new(SimConfig::default()).unwrap();
    let q = sim.ground_truth().q_rad;
    let r = Renderer::new(
        default_camera(),
        RenderConfig {
            table: false,
            ..quiet()
        },
    )
    .unwrap();
    assert!(r.n_triangles() > 10_000, "{}", r.n_triangles());
    let t = std::time::Instant::now();
    let frame = r.render(0, 0.0, &q, &[0.0; 7]);
    eprintln!(
        "one 640x480 frame in {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    let kps = sim.project_keypoints(&q);
    for (k, p) in kps.iter().enumerate().skip(1) {
        let p = p.unwrap();
        let (x, y) = (p[0].round() as u32, p[1].round() as u32);
        let c = frame.pixel(x, y).unwrap();
        let bg = background(y);
        let diff: f64 = (0..3).map(|i| (f64::from(c[i]) - bg[i]).abs()).sum();
        assert!(
            diff > 20.0,
            "keypoint {k} at {p:?} shows the background {c:?}"
        );
    }
    // Kept for a look: target/tmp/render.png.
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR"));
    let mat = hal_panda::frame_to_bgr(&frame).unwrap();
    hal_panda::write_image(&dir.join("render.png"), &mat).unwrap();

    // A red box between the camera and the elbow (keypoint 4) hides it.
    let elbow = sim.keypoints_in_world()[4];
    let boxed = Renderer::new(
        default_camera(),
        RenderConfig {
            boxes: vec![WorldBox {
                center_m: [elbow.x, elbow.y - 0.4, elbow.z],
                half_extents_m: [0.05, 0.05, 0.05],
                rgb: [230, 20, 20],
            }],
            ..quiet()
        },
    )
    .unwrap();
    let f = boxed.render(0, 0.0, &q, &[0.0; 7]);
    let p = kps[4].unwrap();
    let c = f.pixel(p[0].round() as u32, p[1].round() as u32).unwrap();
    assert!(
        u32::from(c[0]) > 2 * u32::from(c[1]) + 30 && c[1] == c[2],
        "the box is not in front: {c:?}"
    );
}

#[test]
fn frames_are_deterministic_and_noise_and_blur_change_them() {
    let mut sim = SimPanda::new(SimConfig::default()).unwrap();
    let _ = sim.capture();
    let q = sim.ground_truth().q_rad;
    let r = Renderer::new(default_camera(), RenderConfig::default()).unwrap();
    let a = r.render(3, 0.1, &q, &[0.0; 7]);
    let b = r.render(3, 0.1, &q, &[0.0; 7]);
    assert_eq!(a.rgb(), b.rgb());
    let c = r.render(4, 0.1, &q, &[0.0; 7]);
    assert_ne!(a.rgb(), c.rgb(), "another frame, other noise and light");
    let blur = Renderer::new(
        default_camera(),
        RenderConfig {
            blur_samples: 3,
            exposure_secs: 0.05,
            ..quiet()
        },
    )
    .unwrap();
    let sharp = Renderer::new(default_camera(), quiet()).unwrap();
    let qdot = [0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 0.0];
    assert_ne!(
        blur.render(0, 0.0, &q, &qdot).rgb(),
        sharp.render(0, 0.0, &q, &qdot).rgb()
    );
}

#[test]
fn a_distorted_lens_draws_the_arm_where_its_projection_puts_the_keypoints() {
    let lens = kspace_types::LensDistortion {
        k1: -0.3,
        k2: 0.1,
        p1: 0.002,
        p2: -0.001,
        k3: 0.0,
    };
    let camera = default_camera().with_distortion(lens).unwrap();
    let sim = SimPanda::new(SimConfig {
        camera: camera.clone(),
        ..SimConfig::default()
    })
    .unwrap();
    // A pose reaching out to the image's side, where the lens bends most.
    let mut q = sim.ground_truth().q_rad;
    q[1] = 0.6;
    q[3] = -1.2;
    let bare = RenderConfig {
        table: false,
        ..quiet()
    };
    let distorted = Renderer::new(camera.clone(), bare.clone()).unwrap();
    let pinhole = Renderer::new(default_camera(), bare).unwrap();
    let (_, depth) = distorted.render_with_depth(0, 0.0, &q, &[0.0; 7]);
    let (_, pinhole_depth) = pinhole.render_with_depth(0, 0.0, &q, &[0.0; 7]);
    let kps = sim.project_keypoints(&q);
    let mut world_sim = SimPanda::new(SimConfig::default()).unwrap();
    world_sim.set_moving_joints(&[q[1], q[3], q[5]]).unwrap();
    let mut checked = 0;
    for (k, world) in world_sim.keypoints_in_world().iter().enumerate() {
        // Those the arm's own links leave in sight.
        if pinhole.visible(&pinhole_depth, world, 0.1).is_none() {
            continue;
        }
        checked += 1;
        let seen = distorted.visible(&depth, world, 0.1);
        assert_eq!(
            seen, kps[k],
            "keypoint {k}: the arm is not drawn at {:?}",
            kps[k]
        );
    }
    assert!(checked >= 6, "{checked} keypoints in sight");
    // The distorted silhouette is the pinhole one seen through the lens.
    let (d, s) = (distorted.arm_silhouette(&q), pinhole.arm_silhouette(&q));
    let (w, h) = (640, 480);
    let (mut through_lens, mut same_pixel) = (0, 0);
    for y in 0..h {
        for x in 0..w {
            let n = camera
                .undistort_px([x as f64 + 0.5, y as f64 + 0.5])
                .unwrap();
            let (u, v) = (615.0 * n[0] + 320.0, 615.0 * n[1] + 240.0);
            let inside = (0.0..640.0).contains(&u) && (0.0..480.0).contains(&v);
            let s_lens = inside && s[v as usize * w + u as usize];
            through_lens += usize::from(d[y * w + x] != s_lens);
            same_pixel += usize::from(d[y * w + x] != s[y * w + x]);
        }
    }
    assert!(
        same_pixel > 500 && through_lens * 10 < same_pixel,
        "silhouette pixels off: {through_lens} through the lens, {same_pixel} at the same pixel"
    );
}
