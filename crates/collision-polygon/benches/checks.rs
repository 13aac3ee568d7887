//! The edge and state checks on the study's scenes, with either geometry
//! kernel: 1,000 swept-edge checks between nearby synthetic arm poses (nine
//! keypoints, segments of 40-70 px from a base at the bottom of the image)
//! and 1,000 state checks, per scene. `cargo bench -p collision-polygon`.

#![allow(missing_docs)] // criterion's macros generate undocumented items

use collision_polygon::{CheckMode, Kernel, PolygonChecker, Scene};
use criterion::{Criterion, criterion_group, criterion_main};
use kspace_types::ImageState;

/// A small deterministic generator (no dependency for a benchmark).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A chain of nine keypoints from the base, each turn within +-`spread`.
fn pose(rng: &mut Lcg) -> Vec<[f64; 2]> {
    let mut p = [230.0, 400.0];
    let mut heading = -std::f64::consts::FRAC_PI_2;
    let mut out = vec![p];
    for _ in 0..8 {
        heading += (rng.next() - 0.5) * 1.6;
        let len = 40.0 + 30.0 * rng.next();
        p = [p[0] + len * heading.cos(), p[1] + len * heading.sin()];
        out.push(p);
    }
    out
}

/// The pose moved a little (a roadmap edge between neighbours).
fn nudge(rng: &mut Lcg, a: &[[f64; 2]]) -> Vec<[f64; 2]> {
    a.iter()
        .enumerate()
        .map(|(i, p)| {
            let s = 6.0 * i as f64;
            [p[0] + (rng.next() - 0.5) * s, p[1] + (rng.next() - 0.5) * s]
        })
        .collect()
}

fn scenes() -> Vec<(String, Scene)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes");
    [
        "rectangle",
        "circle",
        "triangle",
        "multi-1",
        "multi-3",
        "shelf",
    ]
    .iter()
    .map(|n| {
        let s = Scene::load(&dir.join(format!("{n}.json"))).expect("a fixture scene");
        ((*n).to_owned(), s)
    })
    .collect()
}

fn bench(c: &mut Criterion) {
    let mut rng = Lcg(7);
    let edges: Vec<(ImageState, ImageState)> = (0..1000)
        .map(|_| {
            let a = pose(&mut rng);
            let b = nudge(&mut rng, &a);
            (
                ImageState::new(&a).expect("finite"),
                ImageState::new(&b).expect("finite"),
            )
        })
        .collect();
    for (name, scene) in scenes() {
        for (kname, kernel) in [("parry", Kernel::Parry), ("direct", Kernel::Direct)] {
            let checker = PolygonChecker::new(&scene, CheckMode::Swept)
                .expect("valid")
                .with_kernel(kernel);
            c.bench_function(&format!("1000 swept edges/{name}/{kname}"), |b| {
                b.iter(|| {
                    edges
                        .iter()
                        .filter(|(x, y)| checker.edge_clear(x, y).unwrap_or(false))
                        .count()
                });
            });
            c.bench_function(&format!("1000 states/{name}/{kname}"), |b| {
                b.iter(|| {
                    edges
                        .iter()
                        .filter(|(x, _)| checker.state_hits(x, 0.0))
                        .count()
                });
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
