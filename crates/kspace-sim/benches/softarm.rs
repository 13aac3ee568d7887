//! The soft arm's speed: one simulated second of a moving command (500
//! physics steps of 2 ms, the markers seen at 30 Hz), bare and with the
//! 3-D judge at every step. Real time is 1 s, so the factor faster than
//! real time is 1 s over the measured time. And one rendered 640x480
//! frame of the arm with its marker bands (noise and lighting on).

#![allow(missing_docs)] // criterion's macros generate undocumented items

use criterion::{Criterion, criterion_group, criterion_main};

use std::sync::Arc;

use kspace_sim::panda::judge::Body;
use kspace_sim::softarm::{SoftArm, SoftArmJudge, SoftArmLook, SoftArmRenderer, SoftArmSimConfig};
use kspace_types::{KeypointCamera, VelocityRobot};
use nalgebra::Point3;

/// One simulated second of a moving command on `arm`.
fn second(arm: &mut SoftArm, k: &mut u64) {
    for _ in 0..30 {
        *k += 1;
        let u = 0.01 * (*k as f64 * 0.05).sin();
        arm.command_velocity(&[u, -u, u], 1.0 / 30.0)
            .expect("a command within the limits");
        std::hint::black_box(arm.capture().expect("a frame"));
    }
}

fn one_simulated_second(c: &mut Criterion) {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("the default arm");
    let mut k = 0u64;
    c.bench_function("softarm: 1 s simulated (500 steps, 30 frames)", |b| {
        b.iter(|| second(&mut arm, &mut k));
    });
}

/// The same with the 3-D judge checking the true tube against a box
/// beside it at every step (as `run --robot softarm` does).
fn one_judged_second(c: &mut Criterion) {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("the default arm");
    let corners: Vec<Point3<f64>> = (0..8)
        .map(|i| {
            let pick = |bit: usize, lo: f64, hi: f64| if i >> bit & 1 == 0 { lo } else { hi };
            Point3::new(pick(0, 0.25, 0.45), pick(1, -0.2, 0.2), pick(2, 0.3, 0.6))
        })
        .collect();
    let body = Body::from_points("box", &corners).expect("a box");
    arm.watch(Arc::new(SoftArmJudge::new(vec![body], Some(0.0))));
    let mut k = 0u64;
    c.bench_function("softarm: 1 s simulated and judged at every step", |b| {
        b.iter(|| second(&mut arm, &mut k));
    });
}

/// One rendered frame of the settled arm.
fn one_rendered_frame(c: &mut Criterion) {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("the default arm");
    arm.place(&[0.02, -0.01, 0.015], 2.0).expect("a placement");
    let truth = arm.ground_truth();
    let renderer = SoftArmRenderer::new(&arm, SoftArmLook::default()).expect("a renderer");
    let mut seq = 0u64;
    c.bench_function("softarm: one rendered 640x480 frame", |b| {
        b.iter(|| {
            seq += 1;
            std::hint::black_box(renderer.render(seq, &truth))
        });
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = one_simulated_second, one_judged_second, one_rendered_frame
}
criterion_main!(benches);
