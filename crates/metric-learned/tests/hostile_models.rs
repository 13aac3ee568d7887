//! Models whose outputs are not finite, or that never return, are refused
//! at load (fixtures made by `fixtures/models/make.py`).
//!
//! Its own process with its own `main`: the hanging model's probe thread
//! never ends, and a process that exits normally with that thread still
//! inside the interpreter crashes in libtorch's teardown (SIGSEGV) now and
//! then, under libtest's harness and with `std::process::exit` alike (one
//! run in twenty here; it failed a CI run). It ends with
//! `metric_learned::exit`, as the CLI does, which skips that teardown when
//! a probe is stuck: 200 runs in a row exited 0.

use std::path::Path;
use std::time::{Duration, Instant};

use metric_learned::{LearnedMetric, LoadOptions};

fn main() {
    if std::env::args().any(|a| a == "--list") {
        // `cargo test -- --list` asks harness-less tests what they hold.
        println!("hostile_models: test");
        return;
    }
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/models");
    let err = LearnedMetric::load(&fixtures.join("nan.pt"), 9)
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("nan.pt") && err.contains("non-finite"),
        "{err}"
    );

    let options = LoadOptions {
        probe_timeout: Duration::from_secs(3),
        ..LoadOptions::default()
    };
    let started = Instant::now();
    let err = LearnedMetric::load_with(&fixtures.join("hangs.pt"), 9, &options)
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("hangs.pt") && err.contains("did not answer"),
        "{err}"
    );
    assert!(started.elapsed() < Duration::from_secs(30));
    assert_eq!(
        metric_learned::stuck_probes(),
        1,
        "the hanging model's probe is counted"
    );

    println!("hostile_models: ok (NaN model and hanging model refused)");
    metric_learned::exit(0)
}
