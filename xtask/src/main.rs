//! Project automation, run as `cargo xtask <command>`.
//!
//! The xtask stays light (no libtorch, no OpenCV): it provides the native
//! dependencies, then shells out to cargo and to `planner-app` for the
//! heavy work. Paths resolve from the project root, wherever it is called.
//!
//! ```text
//! cargo xtask setup [--realsense]   provide libtorch (PyPI wheel) and OpenCV (Debian);
//!                                 librealsense2 (pyrealsense2 wheel) for feature realsense
//! cargo xtask collect [ARGS]        collect a dataset on the simulator (planner-app dataset collect)
//! cargo xtask train [ARGS]          train the learned distance (planner-app model train)
//! cargo xtask train-detector [ARGS] render labelled images, train the keypoint detector
//! cargo xtask wheel [--debug]       the Python package's wheel (maturin) into target/wheels
//! cargo xtask test                  every test (franka-sim, the browser and the Python package included)
//! cargo xtask lint                  fmt check, clippy -D warnings (with and without the backends)
//! cargo xtask fuzz [--secs N] [T..]  fuzz every loader (or the targets named) N s each; --ci: CI's short run
//! cargo xtask demo [--out DIR]      the whole pipeline on the simulator, with the report
//! ```

mod fuzz;
mod fuzz_cli;
mod fuzz_http;
mod setup;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};

const USAGE: &str = "\
usage: cargo xtask <command> [args]

commands:
  setup      provide libtorch (built from the PyPI torch wheel, or $LIBTORCH) and OpenCV (Debian);
             with --realsense also librealsense2 (from the pyrealsense2 wheel) for feature realsense
  collect    collect a dataset on the simulator; args go to `planner-app dataset collect`
             (default: --out data/dataset)
  train      train the learned distance; args go to `planner-app model train`
             (default: --dataset data/dataset --out data/model.pt)
  train-detector
             render labelled images of the simulated arm and train the keypoint detector, unless
             its recipe is unchanged; args go to `planner-app detector make` (default: --out data/detector.pt)
  wheel      [--debug] build the Python package `kspace` (crates/kspace-py, maturin) into
             target/wheels; --debug: the dev profile (faster to build, slower to run)
  test       every test of the workspace, the Franka backend's against franka-sim and the
             page's in headless Chromium (neither may skip), a motion through robot check,
             and the Python package's pytest suite against a wheel it builds
  lint       rustfmt check, clippy with warnings denied (with and without features franka and
             realsense)
  fuzz       [--secs N] [--seed S] [TARGET...] fuzz every loader with libFuzzer, N seconds a
             target (default 60), the command line (target cli) and the page's HTTP API (target
             http), those two from seed S; targets: dataset dataset_json roadmap scene path
             model_card kpdg image_state cli http; --ci: CI's run (10 s a loader, 45 s cli,
             20 s http)
  demo       collect, train, build the three roadmaps, plan and servo the paper's scenes,
             write the report (default: --out out/demo); reuses finished steps
";

fn main() {
    if let Err(e) = run() {
        eprintln!("xtask: error: {e:#}");
        std::process::exit(1);
    }
}

fn run() -> Result<()> {
    let mut args = std::env::args().skip(1);
    let Some(command) = args.next() else {
        eprint!("{USAGE}");
        bail!("no command given");
    };
    let rest: Vec<String> = args.collect();
    let root = project_root();
    std::env::set_current_dir(&root).with_context(|| format!("cannot enter {}", root.display()))?;
    match command.as_str() {
        "setup" => {
            setup::all(&root)?;
            if rest.iter().any(|a| a == "--realsense") {
                let pc = setup::librealsense(&root)?;
                pkg_config_path(&pc)?;
            }
            Ok(())
        }
        "collect" => {
            let mut app = vec!["dataset".to_owned(), "collect".to_owned()];
            if !rest.iter().any(|a| a == "--out") {
                app.extend(["--out".to_owned(), "data/dataset".to_owned()]);
            }
            app.extend(rest);
            setup::all(&root)?;
            planner_app(&root, &app)
        }
        "train" => {
            let mut app = vec!["model".to_owned(), "train".to_owned()];
            if !rest.iter().any(|a| a == "--dataset") {
                app.extend(["--dataset".to_owned(), "data/dataset".to_owned()]);
            }
            if !rest.iter().any(|a| a == "--out") {
                app.extend(["--out".to_owned(), "data/model.pt".to_owned()]);
            }
            app.extend(rest);
            setup::all(&root)?;
            planner_app(&root, &app)
        }
        "train-detector" => {
            // Rendered images and training in one step, skipped while the
            // model's recipe matches the renderer and the settings.
            setup::all(&root)?;
            let mut app = vec!["detector".to_owned(), "make".to_owned()];
            app.extend(rest);
            planner_app(&root, &app)
        }
        "wheel" => {
            let debug = rest.iter().any(|a| a == "--debug");
            if let Some(other) = rest.iter().find(|a| *a != "--debug") {
                bail!("wheel takes only --debug, not {other:?}");
            }
            let whl = wheel(&root, !debug)?;
            println!("{}", whl.display());
            Ok(())
        }
        "test" => test(&root),
        "lint" => lint(&root),
        "fuzz" => {
            setup::all(&root)?;
            fuzz::main(&root, &rest)
        }
        "demo" => {
            let mut app = vec!["demo".to_owned()];
            if !rest.iter().any(|a| a == "--out") {
                app.extend(["--out".to_owned(), "out/demo".to_owned()]);
            }
            app.extend(rest);
            setup::all(&root)?;
            planner_app(&root, &app)
        }
        "help" | "--help" | "-h" => {
            print!("{USAGE}");
            Ok(())
        }
        other => {
            eprint!("{USAGE}");
            bail!("unknown command {other:?}")
        }
    }
}

/// The workspace root: the parent of this crate's manifest folder.
fn project_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask lives one folder below the project root")
        .to_owned()
}

fn cargo() -> Command {
    Command::new(std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into()))
}

/// `planner-app` as `cargo test` builds it (the test profile, in the
/// target folder: `$CARGO_TARGET_DIR` or `target/`).
fn test_binary(root: &Path) -> PathBuf {
    target_dir(root).join("debug/planner-app")
}

/// Runs a command, failing with its description when it fails.
fn run_cmd(mut cmd: Command, what: &str) -> Result<()> {
    eprintln!("xtask: {what}");
    let status = cmd
        .status()
        .with_context(|| format!("cannot start: {what}"))?;
    if !status.success() {
        bail!("{what} failed ({status})");
    }
    Ok(())
}

/// Builds and runs the release `planner-app` with `args`.
fn planner_app(root: &Path, args: &[String]) -> Result<()> {
    let mut build = cargo();
    build
        .current_dir(root)
        .args(["build", "--release", "--quiet", "--package", "planner-app"]);
    run_cmd(build, "cargo build --release --package planner-app")?;
    let mut app = Command::new(root.join("target/release/planner-app"));
    app.current_dir(root).args(args);
    run_cmd(app, &format!("planner-app {}", args.join(" ")))
}

/// The optional backends (and the soft arm in MuJoCo) `cargo xtask test`
/// builds, lints and tests too.
const FEATURES: &str = "planner-app/franka,planner-app/realsense,kspace-sim/softarm";

/// Checks that cargo's builds will find librealsense2's pkg-config file:
/// `.cargo/config.toml` points PKG_CONFIG_PATH there unless the caller set
/// their own, which must then include it.
fn pkg_config_path(pc_dir: &Path) -> Result<()> {
    let want = pc_dir.canonicalize().unwrap_or_else(|_| pc_dir.to_owned());
    let set = std::env::var_os("PKG_CONFIG_PATH").unwrap_or_default();
    let found = std::env::split_paths(&set).any(|p| p.canonicalize().is_ok_and(|p| p == want));
    if !found {
        bail!(
            "PKG_CONFIG_PATH is set to {:?} without {}; add that folder to it (feature `realsense` needs librealsense2's pkg-config file)",
            set,
            want.display()
        );
    }
    Ok(())
}

fn clippy(root: &Path, features: Option<&str>) -> Result<()> {
    let mut clippy = cargo();
    clippy
        .current_dir(root)
        .args(["clippy", "--workspace", "--all-targets", "--quiet"]);
    if let Some(f) = features {
        clippy.args(["--features", f]);
    }
    clippy.args(["--", "-D", "warnings"]);
    let what = match features {
        Some(f) => format!("cargo clippy --workspace --all-targets --features {f} -- -D warnings"),
        None => "cargo clippy --workspace --all-targets -- -D warnings".to_owned(),
    };
    run_cmd(clippy, &what)
}

/// Disk a clean `cargo xtask test` needs, in GB, with room to spare:
/// measured on a clean clone, 5.0 GB under `target/` (the test build,
/// both clippy runs and the fuzz build) and 1.2 GB under `.cache/`.
const TEST_DISK_GB: f64 = 8.0;

/// Free space on the file system holding `path`, in GB, from `df`; `None`
/// where `df` is missing or prints something unexpected.
fn free_gb(path: &Path) -> Option<f64> {
    let out = Command::new("df").arg("-Pk").arg(path).output().ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    parse_df_free_gb(&text)
}

/// The "Available" column (KiB) of `df -Pk`'s second line, in GB.
fn parse_df_free_gb(text: &str) -> Option<f64> {
    let line = text.lines().nth(1)?;
    let kib: f64 = line.split_whitespace().nth(3)?.parse().ok()?;
    Some(kib * 1024.0 / 1e9)
}

/// Says up front when the disk looks too small for the whole run, rather
/// than leaving the user a linker's bus error half an hour in.
fn warn_if_disk_short(root: &Path) {
    match free_gb(root) {
        Some(free) if free < TEST_DISK_GB => eprintln!(
            "xtask: warning: {free:.1} GB free beside {}; a clean test run needs about {TEST_DISK_GB:.0} GB (a linker that runs out of disk dies with a bus error)",
            root.display()
        ),
        Some(free) => eprintln!("xtask: {free:.1} GB free on disk"),
        None => {}
    }
}

fn test(root: &Path) -> Result<()> {
    warn_if_disk_short(root);
    setup::all(root)?;
    setup::browser()?;
    let franka_python = setup::franka_sim(root)?;
    pkg_config_path(&setup::librealsense(root)?)?;
    let mut tests = cargo();
    tests
        .current_dir(root)
        .args(["test", "--workspace", "--features", FEATURES])
        .env("KSPACE_FRANKA_SIM_PYTHON", &franka_python)
        // Neither the Franka backend's tests against franka-sim nor the
        // page's in a real headless browser may skip.
        .env("KSPACE_REQUIRE_FRANKA_SIM", "1")
        .env("KSPACE_REQUIRE_BROWSER", "1");
    run_cmd(
        tests,
        &format!(
            "cargo test --workspace --features {FEATURES} (franka-sim for the Franka backend, headless Chromium for the page; no RealSense camera here)"
        ),
    )?;
    python_tests(root)?;
    franka_drive(root, &franka_python)
}

/// The target folder: `$CARGO_TARGET_DIR` or `target/`.
fn target_dir(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), |dir| root.join(dir))
}

/// Builds the Python package's wheel with maturin into `target/wheels`
/// (release, or the dev profile) and returns its path. The wheel links
/// the system's OpenCV and loads libtorch from the `torch` wheel beside it
/// (else from `$LIBTORCH`), so it is tagged `linux`, not `manylinux`, and
/// nothing is bundled into it.
fn wheel(root: &Path, release: bool) -> Result<PathBuf> {
    setup::all(root)?;
    let python = setup::python_tools(root)?;
    let out = target_dir(root).join("wheels");
    let ours = |p: &Path| {
        p.file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with("kspace-") && n.ends_with(".whl"))
    };
    if let Ok(entries) = std::fs::read_dir(&out) {
        for e in entries.flatten() {
            if ours(&e.path()) {
                std::fs::remove_file(e.path())
                    .with_context(|| format!("cannot remove {}", e.path().display()))?;
            }
        }
    }
    let mut build = Command::new(python.with_file_name("maturin"));
    build
        .current_dir(root)
        .args(["build", "--quiet", "-m", "crates/kspace-py/Cargo.toml"])
        .args(["--compatibility", "linux", "--auditwheel", "skip", "-o"])
        .arg(&out);
    if release {
        build.arg("--release");
    }
    run_cmd(
        build,
        &format!(
            "maturin build{} -m crates/kspace-py/Cargo.toml",
            if release { " --release" } else { "" }
        ),
    )?;
    std::fs::read_dir(&out)
        .with_context(|| format!("cannot read {}", out.display()))?
        .flatten()
        .map(|e| e.path())
        .find(|p| ours(p))
        .with_context(|| format!("maturin wrote no kspace wheel into {}", out.display()))
}

/// Installs a freshly built wheel (dev profile) into `.cache/kspace-py`
/// and runs the package's pytest suite.
fn python_tests(root: &Path) -> Result<()> {
    let whl = wheel(root, false)?;
    let python = setup::python_tools(root)?;
    let mut install = Command::new(&python);
    install
        .args(["-m", "pip", "install", "-q", "--disable-pip-version-check"])
        .args(["--force-reinstall", "--no-deps"])
        .arg(&whl);
    run_cmd(install, &format!("pip install {}", whl.display()))?;
    let mut pytest = Command::new(&python);
    pytest
        .current_dir(root)
        .args(["-m", "pytest", "-q", "-p", "no:cacheprovider"])
        .arg("crates/kspace-py/tests");
    run_cmd(pytest, "pytest crates/kspace-py/tests (the Python package)")
}

/// `cargo xtask lint`: rustfmt's check and clippy with warnings denied,
/// with and without the hardware backends.
fn lint(root: &Path) -> Result<()> {
    setup::all(root)?;
    pkg_config_path(&setup::librealsense(root)?)?;
    let mut fmt = cargo();
    fmt.current_dir(root).args(["fmt", "--all", "--check"]);
    run_cmd(fmt, "cargo fmt --all --check")?;
    clippy(root, None)?;
    clippy(root, Some(FEATURES))
}

/// Starts franka-sim on loopback (motion limits enforced) and drives a
/// short motion through `planner-app robot check --motion`; fails on any
/// error or on a limit violation in the server's log.
fn franka_drive(root: &Path, python: &Path) -> Result<()> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .context("no free loopback port")?
        .port();
    let log_path = root.join("target/franka-sim-drive.log");
    let log = std::fs::File::create(&log_path)
        .with_context(|| format!("cannot create {}", log_path.display()))?;
    eprintln!(
        "xtask: franka-sim on 127.0.0.1:{port}, log {}",
        log_path.display()
    );
    let mut server = Command::new(python)
        .arg("-u")
        .arg(root.join("fixtures/franka-sim/serve.py"))
        .arg(port.to_string())
        .env("FR3_MJCF", root.join("fixtures/franka-sim/fr3.xml"))
        .stdout(log)
        .stderr(std::process::Stdio::null())
        .spawn()
        .context("cannot start franka-sim")?;
    let result = (|| -> Result<()> {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            if std::time::Instant::now() > deadline {
                bail!("franka-sim did not listen within 60 s");
            }
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
        std::thread::sleep(std::time::Duration::from_millis(1500));
        // `cargo test --workspace --features ...` has just built this
        // binary, with the backends, for the command line's tests: running
        // it saves a build (`cargo run --package planner-app` resolves
        // features without the rest of the workspace and builds it again).
        let bin = test_binary(root);
        if !bin.is_file() {
            bail!(
                "{} is missing: `cargo test --workspace` should have built it",
                bin.display()
            );
        }
        let mut app = Command::new(&bin);
        app.current_dir(root).args([
            "robot",
            "check",
            "--robot",
            &format!("franka:127.0.0.1:{port}"),
            "--motion",
        ]);
        run_cmd(
            app,
            "planner-app robot check --robot franka:... --motion against franka-sim",
        )?;
        let text = std::fs::read_to_string(&log_path).unwrap_or_default();
        if let Some(line) = text.lines().find(|l| l.contains("motion limit violated")) {
            bail!("franka-sim reported a limit violation: {line}");
        }
        eprintln!("xtask: franka-sim reported no limit violation");
        Ok(())
    })();
    let _ = server.kill();
    let _ = server.wait();
    result
}

#[cfg(test)]
mod tests {
    use super::parse_df_free_gb;

    #[test]
    fn df_available_column_read_in_gb() {
        let text = "Filesystem     1024-blocks     Used Available Capacity Mounted on\n\
                    /dev/vda         264092676 65011364  31457280      68% /\n";
        let gb = parse_df_free_gb(text).expect("a df line");
        assert!((gb - 32.212_254_72).abs() < 1e-6, "{gb}");
    }

    #[test]
    fn df_output_without_a_data_line_reads_none() {
        assert_eq!(
            parse_df_free_gb("Filesystem 1024-blocks Used Available\n"),
            None
        );
        assert_eq!(
            parse_df_free_gb("Filesystem\n/dev/vda 1 2 many 3% /\n"),
            None
        );
    }
}
