//! What several of the CLI's test files share: running the binary and a
//! small simulated image roadmap.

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
