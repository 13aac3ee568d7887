//! The soft arm's speed: one simulated second of a moving command (500
//! physics steps of 2 ms, the markers seen at 30 Hz). Real time is 1 s, so
//! the factor faster than real time is 1 s over the measured time.

#![allow(missing_docs)] // criterion's macros generate undocumented items

use criterion::{Criterion, criterion_group, criterion_main};

use kspace_sim::softarm::{SoftArm, SoftArmSimConfig};
use kspace_types::{KeypointCamera, VelocityRobot};

fn one_simulated_second(c: &mut Criterion) {
    let mut arm = SoftArm::new(SoftArmSimConfig::default()).expect("the default arm");
    let mut k = 0u64;
    c.bench_function("softarm: 1 s simulated (500 steps, 30 frames)", |b| {
        b.iter(|| {
            for _ in 0..30 {
                k += 1;
                let u = 0.01 * (k as f64 * 0.05).sin();
                arm.command_velocity(&[u, -u, u], 1.0 / 30.0)
                    .expect("a command within the limits");
                std::hint::black_box(arm.capture().expect("a frame"));
            }
        });
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = one_simulated_second
}
criterion_main!(benches);
