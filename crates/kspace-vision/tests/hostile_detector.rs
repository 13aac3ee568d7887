//! A detector whose forward pass never returns (`fixtures/models/hangs.pt`,
//! an endless loop) is refused after its probe's timeout, instead of
//! hanging `detector detect`, `run` and `ui` for good.
//!
//! Its own process with its own `main`, as `metric-learned`'s
//! `hostile_models`: the hanging model's probe thread never ends, and the
//! process must end through `metric_learned::exit`, which skips libtorch's
//! teardown under that thread.

use std::path::Path;
use std::time::{Duration, Instant};

use kspace_vision::TorchDetector;

fn main() {
    if std::env::args().any(|a| a == "--list") {
        // `cargo test -- --list` asks harness-less tests what they hold.
        println!("hostile_detector: test");
        return;
    }
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/models");
    let started = Instant::now();
    let err = TorchDetector::load_with_timeout(
        &fixtures.join("hangs.pt"),
        9,
        [64, 48],
        Duration::from_secs(3),
    )
    .expect_err("must fail")
    .to_string();
    assert!(
        err.contains("hangs.pt") && err.contains("did not answer a blank"),
        "{err}"
    );
    assert!(started.elapsed() < Duration::from_secs(30));
    assert_eq!(
        metric_learned::stuck_probes(),
        1,
        "the hanging detector's probe is counted"
    );
    let err = TorchDetector::load(&fixtures.join("nan.pt"), 9, [64, 48])
        .expect_err("a [B, 3] model is no heatmap detector")
        .to_string();
    assert!(err.contains("nan.pt"), "{err}");
    println!("hostile_detector: ok (a detector that never answers is refused)");
    metric_learned::exit(0)
}
