//! `cargo xtask fuzz`: coverage-guided fuzzing of every loader with
//! libFuzzer (the `fuzz/` workspace), on stable Rust.
//!
//! The targets are built with the sanitizer-coverage flags cargo-fuzz
//! uses (no sanitizer, so no nightly), for the host triple given
//! explicitly so build scripts and proc macros stay uninstrumented. Each
//! target first replays its committed inputs (`fuzz/seeds/T` and the
//! crashes found before, `fuzz/regressions/T`), then fuzzes for its share
//! of the time from a working corpus in `target/fuzz/corpus/T`. An input
//! that panics, aborts, runs over a second or allocates over 1 GB is a
//! finding: it is saved under `target/fuzz/artifacts/T/` and the command
//! fails naming it. Copy it into `fuzz/regressions/T/` once fixed.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

/// Every target, in `fuzz/Cargo.toml`'s order.
pub const TARGETS: [&str; 8] = [
    "dataset",
    "dataset_json",
    "roadmap",
    "scene",
    "path",
    "model_card",
    "kpdg",
    "image_state",
];

/// The targets whose inputs are binary files (the others read JSON and get
/// `fuzz/dicts/json.dict`).
const BINARY_TARGETS: [&str; 2] = ["dataset", "roadmap"];

/// The flags cargo-fuzz passes for `--sanitizer none`, plus `cfg(fuzzing)`.
const RUSTFLAGS: &str = "-Cpasses=sancov-module \
    -Cllvm-args=-sanitizer-coverage-level=4 \
    -Cllvm-args=-sanitizer-coverage-inline-8bit-counters \
    -Cllvm-args=-sanitizer-coverage-pc-table \
    -Cllvm-args=-sanitizer-coverage-trace-compares \
    --cfg fuzzing";

/// What one target did.
#[derive(Debug)]
pub struct Outcome {
    /// The target.
    pub target: &'static str,
    /// Inputs executed while fuzzing.
    pub executions: u64,
    /// Wall time fuzzing, seconds.
    pub secs: u64,
}

/// Seconds of fuzzing a loader in CI (`--ci`).
const CI_LOADER_SECS: u64 = 10;

/// Seconds of the CLI fuzz in CI.
const CI_CLI_SECS: u64 = 45;

/// Seconds of the page's HTTP fuzz in CI.
const CI_HTTP_SECS: u64 = 20;

/// The optional backends the CI's fuzz builds the app with (what `cargo
/// xtask test` leaves built).
const CI_FEATURES: &str = super::FEATURES;

/// Parses `cargo xtask fuzz [--secs N] [--seed S] [--ci] [TARGET...]`: N
/// seconds a target (default 60); `cli` is the command-line fuzz and
/// `http` the page's, S their seed (default: from the clock, printed);
/// `--ci` is CI's short run of everything (10 s a loader, 45 s the
/// command line, 20 s the page: about 2.5 minutes after the build).
pub fn main(root: &Path, args: &[String]) -> Result<()> {
    if args.iter().any(|a| a == "--ci") {
        if args.len() > 1 {
            bail!("--ci takes no other argument: it runs every target for CI's time");
        }
        let outcomes = run(root, &TARGETS, CI_LOADER_SECS)?;
        report(&outcomes);
        run_cli(root, CI_CLI_SECS, None, Some(CI_FEATURES))?;
        return run_http(root, CI_HTTP_SECS, None, Some(CI_FEATURES));
    }
    let mut secs = 60;
    let mut seed = None;
    let mut cli = false;
    let mut http = false;
    let mut targets = Vec::new();
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--secs" => {
                let v = it.next().context("--secs needs a value")?;
                secs = v
                    .parse()
                    .ok()
                    .filter(|s| (1..=86_400).contains(s))
                    .with_context(|| format!("--secs {v}: 1 to 86400 seconds"))?;
            }
            "--seed" => {
                let v = it.next().context("--seed needs a value")?;
                seed = Some(v.parse().with_context(|| format!("--seed {v}: a number"))?);
            }
            "cli" => cli = true,
            "http" => http = true,
            t => match TARGETS.iter().find(|n| **n == t) {
                Some(n) => targets.push(*n),
                None => bail!(
                    "unknown fuzz target {t:?}; the targets: {}",
                    TARGETS.join(", ")
                ),
            },
        }
    }
    if targets.is_empty() && !cli && !http {
        targets = TARGETS.to_vec();
        cli = true;
        http = true;
    }
    let outcomes = if targets.is_empty() {
        Vec::new()
    } else {
        run(root, &targets, secs)?
    };
    report(&outcomes);
    if cli {
        run_cli(root, secs, seed, None)?;
    }
    if http {
        run_http(root, secs, seed, None)?;
    }
    Ok(())
}

/// Builds `planner-app` as `cargo test --workspace` with `features`
/// leaves it (the same build, so nothing is compiled again after it;
/// `cargo build --package planner-app` resolves features without the rest
/// of the workspace and its dev-dependencies, and builds it again).
fn build_app(root: &Path, features: Option<&str>) -> Result<()> {
    let mut build = super::cargo();
    build
        .current_dir(root)
        .args(["test", "--no-run", "--quiet", "--workspace"]);
    if let Some(f) = features {
        build.args(["--features", f]);
    }
    super::run_cmd(
        build,
        "cargo test --no-run --workspace (the app as the tests build it)",
    )
}

/// Builds `planner-app` ([`build_app`]) and runs the CLI fuzz for `secs`
/// seconds.
pub fn run_cli(root: &Path, secs: u64, seed: Option<u64>, features: Option<&str>) -> Result<()> {
    let seed = seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_secs())
    });
    build_app(root, features)?;
    eprintln!(
        "xtask: CLI fuzz for {secs} s, seed {seed} (`cargo xtask fuzz cli --seed {seed}` repeats it)"
    );
    let app = super::test_binary(root);
    let o = crate::fuzz_cli::run(root, &app, secs, seed)?;
    eprintln!(
        "xtask:   cli           {:>10} command lines, no finding ({} clear errors, {} past the 20 s limit)",
        o.runs, o.errors, o.timeouts
    );
    Ok(())
}

/// Builds `planner-app` as [`run_cli`] does and runs the page's HTTP
/// fuzz for `secs` seconds.
pub fn run_http(root: &Path, secs: u64, seed: Option<u64>, features: Option<&str>) -> Result<()> {
    let seed = seed.unwrap_or_else(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(1, |d| d.as_secs())
    });
    build_app(root, features)?;
    eprintln!(
        "xtask: HTTP fuzz of the page for {secs} s, seed {seed} (`cargo xtask fuzz http --seed {seed}` repeats it)"
    );
    let app = super::test_binary(root);
    let o = crate::fuzz_http::run(root, &app, secs, seed)?;
    eprintln!(
        "xtask:   http          {:>10} requests, no finding ({} answered 2xx, {} refused 4xx, {} closed unanswered)",
        o.requests, o.ok, o.refused, o.closed
    );
    Ok(())
}

/// Prints executions per target.
pub fn report(outcomes: &[Outcome]) {
    if outcomes.is_empty() {
        return;
    }
    eprintln!("xtask: fuzzing done, no finding:");
    for o in outcomes {
        eprintln!(
            "xtask:   {:<13} {:>10} executions in {:>4} s ({:.0}/s)",
            o.target,
            o.executions,
            o.secs,
            o.executions as f64 / o.secs.max(1) as f64
        );
    }
}

/// Builds the targets, replays their committed inputs, fuzzes each for
/// `secs` seconds.
pub fn run(root: &Path, targets: &[&'static str], secs: u64) -> Result<Vec<Outcome>> {
    let triple = host_triple()?;
    let fuzz_dir = root.join("fuzz");
    let target_dir = root.join("target/fuzz/build");
    let mut build = super::cargo();
    build
        .current_dir(&fuzz_dir)
        .args([
            "build",
            "--release",
            "--quiet",
            "--bins",
            "--target",
            &triple,
        ])
        .env("CARGO_TARGET_DIR", &target_dir)
        .env("RUSTFLAGS", RUSTFLAGS);
    super::run_cmd(
        build,
        "cargo build --release (fuzz/, libFuzzer targets with coverage)",
    )?;
    let libtorch = std::env::var_os("LIBTORCH")
        .map_or_else(|| root.join(".cache/libtorch"), PathBuf::from)
        .join("lib");
    let mut outcomes = Vec::new();
    for &t in targets {
        let bin = target_dir.join(&triple).join("release").join(t);
        let seeds = fuzz_dir.join("seeds").join(t);
        let regressions = fuzz_dir.join("regressions").join(t);
        let corpus = root.join("target/fuzz/corpus").join(t);
        let artifacts = root.join("target/fuzz/artifacts").join(t);
        for d in [&regressions, &corpus, &artifacts] {
            std::fs::create_dir_all(d).with_context(|| format!("cannot create {}", d.display()))?;
        }
        let mut limits = vec![
            "-rss_limit_mb=1024".to_owned(),
            "-malloc_limit_mb=1024".to_owned(),
            "-timeout=1".to_owned(),
            format!("-artifact_prefix={}/", artifacts.display()),
        ];
        if !BINARY_TARGETS.contains(&t) {
            limits.push(format!(
                "-dict={}",
                fuzz_dir.join("dicts/json.dict").display()
            ));
        }
        let mut replay = Command::new(&bin);
        replay
            .args(&limits)
            .arg("-runs=0")
            .arg(&seeds)
            .arg(&regressions)
            .env("LD_LIBRARY_PATH", &libtorch);
        quiet_run(replay, t, "replaying its seeds and regressions", &artifacts)?;
        let mut fuzz = Command::new(&bin);
        fuzz.args(&limits)
            .arg(format!("-max_total_time={secs}"))
            .arg("-print_final_stats=1")
            .arg(&corpus)
            .arg(&seeds)
            .arg(&regressions)
            .env("LD_LIBRARY_PATH", &libtorch);
        let started = std::time::Instant::now();
        let log = quiet_run(fuzz, t, &format!("fuzzing for {secs} s"), &artifacts)?;
        let executions = log
            .lines()
            .find_map(|l| l.strip_prefix("stat::number_of_executed_units:"))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or(0);
        outcomes.push(Outcome {
            target: t,
            executions,
            secs: started.elapsed().as_secs(),
        });
    }
    Ok(outcomes)
}

/// Runs a libFuzzer binary, keeping its chatter; on failure shows its tail
/// and names the saved input.
fn quiet_run(mut cmd: Command, target: &str, what: &str, artifacts: &Path) -> Result<String> {
    eprintln!("xtask: fuzz target {target}: {what}");
    let out = cmd
        .output()
        .with_context(|| format!("cannot start fuzz target {target}"))?;
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    if !out.status.success() {
        for line in last_lines(&log, 40).lines() {
            eprintln!("  {line}");
        }
        let found: Vec<String> = std::fs::read_dir(artifacts)
            .map(|d| {
                d.flatten()
                    .map(|e| e.path().display().to_string())
                    .collect()
            })
            .unwrap_or_default();
        bail!(
            "fuzz target {target} found a failure ({}); input saved: {}",
            out.status,
            if found.is_empty() {
                "none".to_owned()
            } else {
                found.join(", ")
            }
        );
    }
    Ok(log)
}

/// The last `n` lines of `text`.
pub fn last_lines(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The host's target triple, from `rustc -vV`.
fn host_triple() -> Result<String> {
    let out = Command::new("rustc")
        .arg("-vV")
        .output()
        .context("cannot run rustc -vV")?;
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .map(str::to_owned)
        .context("rustc -vV names no host")
}
