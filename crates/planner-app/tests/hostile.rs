//! Hostile input, round 2: each kind of input that once hung a command,
//! crashed it, ran it out of memory or gave a silent wrong answer, and the
//! clear error (or the documented output) it gets now. A failure is exit
//! code 1 with a message, never a panic (101) or an abort (134).

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

mod support;

fn app(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args(args)
        .output()
        .expect("runs")
}

/// Runs `args`, which must fail cleanly within `secs`: exit code `code`,
/// no panic; returns standard error.
fn fails_within(secs: u64, code: i32, args: &[&str]) -> String {
    let t0 = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawns");
    loop {
        if child.try_wait().expect("waits").is_some() {
            break;
        }
        if t0.elapsed() > Duration::from_secs(secs) {
            let _ = child.kill();
            panic!("planner-app {args:?} still ran after {secs} s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().expect("output");
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(code), "planner-app {args:?}: {err}");
    assert!(!err.contains("panicked"), "planner-app {args:?}: {err}");
    err
}

fn fails(args: &[&str]) -> String {
    fails_within(120, 1, args)
}

fn fixture(rel: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures")
        .join(rel)
        .display()
        .to_string()
}

fn mkfifo(path: &Path) {
    let made = Command::new("mkfifo")
        .arg(path)
        .status()
        .expect("mkfifo runs");
    assert!(made.success());
}

/// Regression: a FIFO or a device given as any input file blocked the
/// command for ever (`dataset info`, `roadmap info`, `plan`, `run`, KPDG
/// import), or read `/dev/zero` until memory ran out. Now each is refused
/// before a byte is read.
#[test]
fn pipes_and_devices_are_refused_as_inputs_at_once() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    support::small_image_roadmap(dir.path());
    mkfifo(&dir.path().join("fifo"));
    let kpdg = dir.path().join("kpdg");
    std::fs::create_dir(&kpdg).expect("mkdir");
    mkfifo(&kpdg.join("000001.json"));
    let scene = fixture("scenes/empty.json");
    let rm = d("image.kspr");
    let fifo = d("fifo");
    let cases: Vec<Vec<&str>> = vec![
        vec!["dataset", "info", &fifo],
        vec!["dataset", "info", "/dev/zero"],
        vec!["roadmap", "info", &fifo],
        vec!["roadmap", "info", "/dev/zero"],
        vec![
            "roadmap",
            "build",
            "--dataset",
            "/dev/urandom",
            "--metric",
            "image",
            "--out",
            "/tmp/never.kspr",
        ],
        vec![
            "plan",
            "--roadmap",
            &rm,
            "--scene",
            &fifo,
            "--start",
            "3",
            "--goal",
            "291",
            "--out",
            "/tmp/never.json",
        ],
        vec![
            "plan",
            "--roadmap",
            &rm,
            "--scene",
            "/dev/zero",
            "--start",
            "3",
            "--goal",
            "291",
            "--out",
            "/tmp/never.json",
        ],
        vec![
            "plan",
            "--roadmap",
            &rm,
            "--scene",
            &scene,
            "--start",
            &fifo,
            "--goal",
            "291",
            "--out",
            "/tmp/never.json",
        ],
        vec![
            "run",
            "--roadmap",
            &rm,
            "--scene",
            "/dev/urandom",
            "--start",
            "3",
            "--goal",
            "291",
        ],
        vec![
            "run",
            "--roadmap",
            &rm,
            "--scene",
            &scene,
            "--start",
            "3",
            "--goal",
            "291",
            "--path",
            &fifo,
        ],
        vec!["model", "info", "/dev/zero"],
        vec!["dataset", "import", "--json", &fifo, "--out", "/tmp/never"],
        vec![
            "dataset",
            "import",
            "--kpdg",
            kpdg.to_str().expect("utf-8"),
            "--out",
            "/tmp/never",
        ],
        vec![
            "ui",
            "--roadmap",
            &rm,
            "--world",
            "/dev/zero",
            "--port",
            "0",
        ],
    ];
    for args in cases {
        let e = fails_within(30, 1, &args);
        assert!(
            e.contains("not a regular file"),
            "planner-app {args:?}: {e}"
        );
    }
}

/// A PNG of 33 bytes that declares 30000 x 30000 pixels (10.7 GB and 18 s
/// of decoding before "unusable image size", once).
fn huge_png(path: &Path) {
    let mut png = b"\x89PNG\r\n\x1a\n\0\0\0\rIHDR".to_vec();
    png.extend_from_slice(&30_000u32.to_be_bytes());
    png.extend_from_slice(&30_000u32.to_be_bytes());
    png.extend_from_slice(&[8, 2, 0, 0, 0, 0, 0, 0, 0]);
    std::fs::write(path, png).expect("write");
}

/// Regression: an image's size was checked only after decoding it.
#[test]
fn an_image_that_declares_a_huge_size_is_refused_before_decoding() {
    let dir = tempfile::tempdir().expect("tempdir");
    let big = dir.path().join("big.png");
    huge_png(&big);
    let big = big.display().to_string();
    let out = dir.path().join("scene.json").display().to_string();
    let model = fixture("detector/panda-sim.pt");
    for args in [
        vec!["detector", "detect", "--model", &model, &big],
        vec![
            "scene", "detect", "--frame", &big, "--empty", &big, "--out", &out,
        ],
    ] {
        let e = fails_within(20, 1, &args);
        assert!(e.contains("declares 30000x30000"), "{args:?}: {e}");
    }
    let kpdg = dir.path().join("kpdg");
    std::fs::create_dir(&kpdg).expect("mkdir");
    huge_png(&kpdg.join("000001.png"));
    std::fs::write(
        kpdg.join("000001.json"),
        r#"{"id": 1, "image_rgb": "000001.png", "keypoints": [[[10, 10, 1]], [[20, 20, 1]]]}"#,
    )
    .expect("write");
    let e = fails_within(
        20,
        1,
        &[
            "detector",
            "import-kpdg",
            kpdg.to_str().expect("utf-8"),
            "--out",
            &dir.path().join("labelled").display().to_string(),
        ],
    );
    assert!(e.contains("declares 30000x30000"), "{e}");
}

/// Regression: `--frames 2^64-1`, `--epochs 2^64-1` were accepted, and
/// `--seeds 2^64-1` failed with "capacity overflow" (exit 101) after
/// creating `--out`; `--threads 100000` aborted libtorch. Each is a usage
/// error (exit 2) naming the bound and its reason, before any work.
#[test]
fn counts_beyond_what_the_machine_holds_are_usage_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let huge = "18446744073709551615";
    for (args, bound) in [
        (
            vec!["dataset", "collect", "--frames", huge, "--out", &d("ds")],
            "10000000",
        ),
        (
            vec![
                "detector",
                "train",
                "--data",
                &d("x"),
                "--out",
                &d("m.pt"),
                "--epochs",
                huge,
            ],
            "100000",
        ),
        (
            vec!["detector", "data", "--out", &d("x"), "--frames", huge],
            "10000",
        ),
        (
            vec!["experiment", "paper", "--out", &d("study"), "--seeds", huge],
            "1000",
        ),
        (
            vec![
                "model",
                "train",
                "--dataset",
                &d("x"),
                "--out",
                &d("m.pt"),
                "--threads",
                "100000",
            ],
            "logical cores",
        ),
        (
            vec![
                "model",
                "train",
                "--dataset",
                &d("x"),
                "--out",
                &d("m.pt"),
                "--batch-size",
                "0",
            ],
            "1..=65536",
        ),
        (vec!["demo", "--epochs", "0"], "1..=100000"),
    ] {
        let e = fails_within(20, 2, &args);
        assert!(e.contains(bound), "{args:?}: {e}");
    }
    assert!(!dir.path().join("study").exists(), "--out was created");
}

/// A change to a dataset's JSON export.
type Edit = Box<dyn Fn(&mut serde_json::Value)>;

/// Regression: a dataset JSON with moving joints `[1, 1, 1]`, joint angles
/// of a million radians or a focal length of 1e-300 px was imported (and
/// `body-width` then reported 0 px radii); a KPDataGenerator velocity of
/// 1e308 rad/s too.
#[test]
fn physically_impossible_datasets_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let out = app(&[
        "dataset",
        "collect",
        "--small",
        "--frames",
        "400",
        "--out",
        &d("ds"),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(d("ds/dataset.json")).expect("json");
    let good: serde_json::Value = serde_json::from_str(&text).expect("parse");
    let edits: [(&str, Edit); 4] = [
        (
            "name joint 1 twice",
            Box::new(|v| v["moving_joints"] = serde_json::json!([1, 1, 1])),
        ),
        (
            "beyond the 100 a joint may turn",
            Box::new(|v| v["frames"][5]["joints_rad"][1] = serde_json::json!(1e6)),
        ),
        (
            "focal lengths",
            Box::new(|v| v["camera"]["fx"] = serde_json::json!(1e-300)),
        ),
        (
            "beyond the 100 any arm reaches",
            Box::new(|v| v["frames"][2]["velocities_rad_s"][0] = serde_json::json!(1e308)),
        ),
    ];
    for (i, (why, edit)) in edits.iter().enumerate() {
        let mut v = good.clone();
        edit(&mut v);
        let file = d(&format!("bad{i}.json"));
        std::fs::write(&file, v.to_string()).expect("write");
        let e = fails(&[
            "dataset",
            "import",
            "--json",
            &file,
            "--out",
            &d(&format!("out{i}")),
        ]);
        assert!(e.contains(why), "{why}: {e}");
    }
}

/// Regression: `--body-radii-px` of the wrong count was accepted; a
/// rectangle of size 1e-17 (or centred at 1e308) panicked inside parry2d
/// (exit 101); `detector detect IMG --json IMG` replaced the image with
/// JSON.
#[test]
fn bad_radii_degenerate_obstacles_and_outputs_over_inputs_are_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let rm = support::small_image_roadmap(dir.path())
        .display()
        .to_string();
    let scene = fixture("scenes/empty.json");
    let plan = |scene: &str, extra: &[&str]| -> Vec<String> {
        [
            "plan",
            "--roadmap",
            &rm,
            "--scene",
            scene,
            "--start",
            "3",
            "--goal",
            "291",
            "--out",
            &d("p.json"),
        ]
        .iter()
        .chain(extra)
        .map(|s| (*s).to_owned())
        .collect()
    };
    let args = plan(&scene, &["--body-radii-px", "5,5"]);
    let e = fails(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(e.contains("2 body radii for a chain of 9 keypoints"), "{e}");
    for (i, shape) in [
        r#"{"type": "rectangle", "center": [300, 200], "size": [1e-17, 1e-17]}"#,
        r#"{"type": "rectangle", "center": [1e308, 200], "size": [40, 40]}"#,
    ]
    .iter()
    .enumerate()
    {
        let file = d(&format!("scene{i}.json"));
        std::fs::write(
            &file,
            format!(
                r#"{{"image_size": [640, 480], "safety_margin_px": 10, "obstacles": [{shape}]}}"#
            ),
        )
        .expect("write");
        for cmd in ["plan", "run"] {
            let mut args = plan(&file, &[]);
            args[0] = cmd.to_owned();
            if cmd == "run" {
                args.truncate(args.len() - 2);
            }
            let e = fails(&args.iter().map(String::as_str).collect::<Vec<_>>());
            assert!(e.contains("obstacle 0"), "{cmd}: {e}");
        }
    }
    // The output is an input: refused, the input untouched.
    let image = dir.path().join("frame.png");
    let out = app(&[
        "robot",
        "check",
        "--save-frame",
        image.to_str().expect("utf-8"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let before = std::fs::read(&image).expect("the frame");
    let model = d("model.pt");
    std::fs::copy(fixture("detector/panda-sim.pt"), &model).expect("copy");
    let model_before = std::fs::read(&model).expect("model");
    let img = image.display().to_string();
    for json in [&img, &model] {
        let e = fails(&[
            "detector", "detect", "--model", &model, &img, "--json", json,
        ]);
        assert!(e.contains("is the input"), "{e}");
    }
    assert_eq!(std::fs::read(&image).expect("frame"), before);
    assert_eq!(std::fs::read(&model).expect("model"), model_before);
}

/// `robot check --save-frame` on the default (simulated) camera saved
/// nothing and exited 0; it saves the rendered view now.
#[test]
fn robot_check_saves_the_simulated_cameras_frame() {
    let dir = tempfile::tempdir().expect("tempdir");
    let frame = dir.path().join("frame.png");
    let out = app(&[
        "robot",
        "check",
        "--save-frame",
        frame.to_str().expect("utf-8"),
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(text.contains("wrote"), "{text}");
    let png = std::fs::read(&frame).expect("the frame was saved");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    assert_eq!(
        u32::from_be_bytes([png[16], png[17], png[18], png[19]]),
        640
    );
}

/// Regression: `run ... | head -c1` and `robot check | head -c1` panicked
/// on the broken pipe (exit 101). A command that moves a robot goes on to
/// its end (and its stop) with its output discarded, its exit code still
/// the job's; one that only prints ends at once with 0.
#[test]
fn a_reader_that_goes_away_ends_nothing_badly() {
    let dir = tempfile::tempdir().expect("tempdir");
    let rm = support::small_image_roadmap(dir.path())
        .display()
        .to_string();
    let scene = fixture("scenes/empty.json");
    let run = [
        "run",
        "--roadmap",
        &rm,
        "--scene",
        &scene,
        "--start",
        "3",
        "--goal",
        "291",
    ];
    let closed = |args: &[&str]| -> Output {
        let mut child = Command::new(env!("CARGO_BIN_EXE_planner-app"))
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawns");
        drop(child.stdout.take());
        child.wait_with_output().expect("waits")
    };
    for args in [
        &run[..],
        &["robot", "check", "--motion"],
        &["roadmap", "info", &rm],
    ] {
        let piped = closed(args);
        let err = String::from_utf8_lossy(&piped.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        let kept = app(args);
        assert_eq!(
            piped.status.code(),
            kept.status.code(),
            "{args:?}: the exit code is the job's: {err}"
        );
        assert!(
            matches!(piped.status.code(), Some(0 | 1)),
            "{args:?}: {err}"
        );
    }
}

/// Regression: a dry run on a recording that ends in a device fault (an
/// unreadable frame, a 1x1 image) exited 0, and a dry run on a camera
/// wrote neither `--json` nor `--png`. A recording that simply ends is the
/// rehearsal's end.
#[test]
fn a_dry_run_that_ends_on_a_device_fault_fails_with_its_outputs_written() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let roadmap = support::small_image_roadmap(dir.path());
    let frames = dir.path().join("frames");
    support::record_node(&roadmap, 3, 24, &frames);
    let rm = roadmap.display().to_string();
    let scene = fixture("scenes/empty.json");
    let detector = fixture("detector/panda-sim.pt");
    let camera = format!("frames:{}", frames.display());
    let dry = |json: &str, png: &str| -> Output {
        app(&[
            "run",
            "--roadmap",
            &rm,
            "--scene",
            &scene,
            "--goal",
            "291",
            "--camera",
            &camera,
            "--detector",
            &detector,
            "--dry-run",
            "--dry-run-secs",
            "600",
            "--json",
            json,
            "--png",
            png,
            "--log",
            &d("dry.csv"),
        ])
    };
    let out = dry(&d("ended.json"), &d("ended.png"));
    assert!(
        out.status.success(),
        "a recording that ends: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("the recording ended"));
    for (i, bad) in [b"not an image".to_vec(), tiny_png()].iter().enumerate() {
        std::fs::write(frames.join("0020.png"), bad).expect("write");
        let (json, png) = (d(&format!("fault{i}.json")), d(&format!("fault{i}.png")));
        let out = dry(&json, &png);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        assert!(err.contains("device fault"), "{err}");
        let v: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&json).expect("--json written")).expect("json");
        assert_eq!(v["success"], false);
        assert!(
            std::fs::metadata(&png).is_ok_and(|m| m.len() > 0),
            "--png written"
        );
    }
}

/// A 1x1 PNG (a valid image of the wrong size).
fn tiny_png() -> Vec<u8> {
    let mat = opencv::core::Mat::new_rows_cols_with_default(
        1,
        1,
        opencv::core::CV_8UC3,
        opencv::core::Scalar::all(0.0),
    )
    .expect("a 1x1 image");
    hal_panda::encode_image(".png", &mat).expect("png")
}

/// Regression: a frame in a `frames:` folder that links outside it was
/// followed, and a FIFO `timestamps.csv` was ignored; `ui --rehearse-secs
/// NaN` was accepted.
#[test]
fn a_recording_folder_is_read_as_it_stands() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let roadmap = support::small_image_roadmap(dir.path());
    let frames = dir.path().join("frames");
    support::record_node(&roadmap, 3, 3, &frames);
    let outside = dir.path().join("outside.png");
    std::fs::rename(frames.join("0002.png"), &outside).expect("move");
    std::os::unix::fs::symlink(&outside, frames.join("0002.png")).expect("symlink");
    let camera = format!("frames:{}", frames.display());
    let e = fails(&["robot", "check", "--camera", &camera]);
    assert!(e.contains("outside the recording's folder"), "{e}");
    std::fs::remove_file(frames.join("0002.png")).expect("rm");
    std::fs::remove_file(frames.join("timestamps.csv")).expect("rm");
    mkfifo(&frames.join("timestamps.csv"));
    let e = fails_within(30, 1, &["robot", "check", "--camera", &camera]);
    assert!(e.contains("named pipe"), "{e}");
    let e = fails(&[
        "ui",
        "--roadmap",
        &d("image.kspr"),
        "--rehearse-secs",
        "NaN",
        "--port",
        "0",
    ]);
    assert!(e.contains("--rehearse-secs NaN"), "{e}");
}
