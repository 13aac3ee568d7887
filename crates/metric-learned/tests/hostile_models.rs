//! Models whose outputs are not finite, or that never return, are refused
//! at load (fixtures made by `fixtures/models/make.py`).
//!
//! Its own process with its own `main`: the hanging model's probe thread
//! never ends, and under libtest's harness the process crashed at exit
//! (SIGSEGV in libtorch's teardown with that thread still inside the
//! interpreter); ending `main` with `process::exit` has not (the CLI ends
//! the same way after an error).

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
    println!("hostile_models: ok (NaN model and hanging model refused)");
    use std::io::Write;
    let _ = std::io::stdout().flush();
    std::process::exit(0)
}
