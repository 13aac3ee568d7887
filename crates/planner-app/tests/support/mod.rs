//! What several of the CLI's test files share: running the binary, a
//! small simulated image roadmap, a recording of the simulated arm.

// Each test file uses its own share of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// Runs `planner-app args`, failing the test with its stderr unless it
/// succeeds.
pub fn app_ok(args: &[&str]) {
    let out = Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args(args)
        .output()
        .expect("runs");
    assert!(
        out.status.success(),
        "planner-app {args:?} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A small simulated dataset in `dir/ds` and its image roadmap
/// `dir/image.kspr` (node 3 and node 291 are the tests' start and goal).
pub fn small_image_roadmap(dir: &Path) -> PathBuf {
    let d = |p: &str| dir.join(p).display().to_string();
    app_ok(&["dataset", "collect", "--small", "--out", &d("ds")]);
    app_ok(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "image",
        "--out",
        &d("image.kspr"),
    ]);
    dir.join("image.kspr")
}

/// Renders `n` frames of the simulated arm at `node`'s joints (fresh
/// noise in each) into `dir` as a recording, 0.1 s apart.
pub fn record_node(roadmap: &Path, node: usize, n: usize, dir: &Path) -> Vec<[f64; 2]> {
    let rm = lazy_prm::Roadmap::<kspace_types::Sample>::load(roadmap).expect("roadmap");
    let sample = &rm.nodes()[node];
    let q: Vec<f64> = sample.joints_rad.clone().expect("joints").into();
    let mut sim =
        kspace_sim::panda::SimPanda::new(kspace_sim::panda::SimConfig::default()).expect("sim");
    sim.set_moving_joints(&q).expect("placed");
    let q_rad = sim.ground_truth().q_rad;
    let renderer = kspace_sim::panda::render::Renderer::new(
        kspace_sim::panda::default_camera(),
        kspace_sim::panda::render::RenderConfig::default(),
    )
    .expect("renderer");
    std::fs::create_dir_all(dir).expect("mkdir");
    let mut times = String::from("file,t_secs\n");
    for i in 0..n {
        let frame = renderer.render(i as u64, 0.0, &q_rad, &[0.0; 7]);
        let name = format!("{i:04}.png");
        let mat = hal_panda::frame_to_bgr(&frame).expect("bgr");
        let png = hal_panda::encode_image(".png", &mat).expect("png");
        std::fs::write(dir.join(&name), png).expect("write");
        times.push_str(&format!("{name},{:.3}\n", 0.1 * i as f64));
    }
    std::fs::write(dir.join("timestamps.csv"), times).expect("timestamps");
    sample.image.points().collect()
}
