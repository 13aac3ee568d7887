//! `run` on a camera that gives pictures: an image folder made here, each
//! frame showing the arm's keypoints of a roadmap node as coloured dots,
//! and a heatmap detector (traced here) that finds each colour. The dry
//! run plans from what it sees and logs the commands it holds back; bad
//! pairings and missing pieces are clear errors.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use kspace_types::{Frame, Sample};
use lazy_prm::Roadmap;
use tch::{CModule, Kind, Tensor};

mod support;

const W: u32 = 640;
const H: u32 = 480;

/// Nine distinct saturated colours, none of them black (the background).
const PALETTE: [[f64; 3]; 9] = [
    [1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [0.0, 0.0, 1.0],
    [1.0, 1.0, 0.0],
    [1.0, 0.0, 1.0],
    [0.0, 1.0, 1.0],
    [1.0, 1.0, 1.0],
    [0.5, 0.0, 0.0],
    [0.0, 0.5, 0.0],
];

/// The tests here run one at a time: the Franka test's simulator keeps a
/// 1 kHz control loop, and a detector training beside it on 2 cores can
/// make it miss its deadlines (a reflex stop).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn app(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args(args)
        .output()
        .expect("runs")
}

fn ok(args: &[&str]) -> String {
    let out = app(args);
    assert!(
        out.status.success(),
        "planner-app {args:?} failed:\n{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

fn fails(args: &[&str]) -> String {
    let out = app(args);
    assert!(
        !out.status.success(),
        "planner-app {args:?} should have failed"
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A detector for the palette: per colour, how close each pixel is to it,
/// pooled 4x4 (stride 4).
fn palette_detector(path: &Path) {
    let example = Tensor::zeros(
        [1, 3, i64::from(H), i64::from(W)],
        (Kind::Float, tch::Device::Cpu),
    );
    // The colours live outside the closure until the module is saved: a
    // tensor made inside a traced closure is recorded by reference.
    let colours: Vec<Tensor> = PALETTE
        .iter()
        .map(|c| Tensor::from_slice(&[c[0] as f32, c[1] as f32, c[2] as f32]).view([1, 3, 1, 1]))
        .collect();
    let m = CModule::create_by_tracing("Palette", "forward", &[example], &mut |xs| {
        let x = &xs[0];
        let maps: Vec<Tensor> = colours
            .iter()
            .map(|c| {
                let d2 = (x - c).square().sum_dim_intlist(1, true, Kind::Float);
                (d2 * -20.0).exp()
            })
            .collect();
        let heat = Tensor::cat(&maps, 1);
        vec![heat.max_pool2d([4, 4], [4, 4], [0, 0], [1, 1], false)]
    })
    .unwrap();
    m.save(path).unwrap();
}

/// A node whose keypoints lie at least 10 px apart and 10 px inside.
fn spread_node(rm: &Roadmap<Sample>) -> usize {
    (0..rm.n_nodes())
        .find(|&i| {
            let p: Vec<[f64; 2]> = rm.nodes()[i].image.points().collect();
            p.iter()
                .all(|a| a[0] > 10.0 && a[1] > 10.0 && a[0] < 630.0 && a[1] < 470.0)
                && p.iter().enumerate().all(|(i, a)| {
                    p.iter()
                        .skip(i + 1)
                        .all(|b| (a[0] - b[0]).hypot(a[1] - b[1]) > 10.0)
                })
        })
        .expect("a node with well-separated keypoints")
}

/// Dots of radius 3 px at `points`, keypoint k in colour k.
fn draw(points: &[[f64; 2]]) -> Frame {
    draw_hiding(points, &[])
}

/// As [`draw`], without the keypoints in `hide` (occluded).
fn draw_hiding(points: &[[f64; 2]], hide: &[usize]) -> Frame {
    dots(points, hide, 0, |k| PALETTE[k].map(|v| (v * 255.0) as u8))
}

/// Dots of radius 3 px at `points` but those in `hide`, keypoint k in
/// `colour(k)`, on a background of grey level `background`.
fn dots(
    points: &[[f64; 2]],
    hide: &[usize],
    background: u8,
    colour: impl Fn(usize) -> [u8; 3],
) -> Frame {
    let mut rgb = vec![background; (W * H * 3) as usize];
    for (k, p) in points.iter().enumerate().filter(|(k, _)| !hide.contains(k)) {
        let c = colour(k);
        let (cx, cy) = (p[0].round() as i64, p[1].round() as i64);
        for y in cy - 3..=cy + 3 {
            for x in cx - 3..=cx + 3 {
                if (x - cx).pow(2) + (y - cy).pow(2) <= 9 {
                    let i = ((y as u32 * W + x as u32) * 3) as usize;
                    rgb[i..i + 3].copy_from_slice(&c);
                }
            }
        }
    }
    Frame::new(0, 0.0, W, H, rgb).unwrap()
}

fn write_frames(dir: &Path, frame: &Frame, n: usize) {
    std::fs::create_dir_all(dir).unwrap();
    let mat = hal_panda::frame_to_bgr(frame).unwrap();
    for i in 0..n {
        let p = dir.join(format!("f{i:04}.png"));
        opencv::imgcodecs::imwrite_def(p.to_str().unwrap(), &mat).unwrap();
    }
}

#[test]
fn a_dry_run_on_recorded_frames_plans_from_what_the_detector_sees() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).display().to_string();
    let rm = Roadmap::<Sample>::load(&support::small_image_roadmap(dir.path())).unwrap();
    let node = spread_node(&rm);
    let points: Vec<[f64; 2]> = rm.nodes()[node].image.points().collect();
    write_frames(&dir.path().join("frames"), &draw(&points), 120);
    let model: PathBuf = dir.path().join("palette.pt");
    palette_detector(&model);
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes/rectangle.json");
    let scene = scene.to_str().unwrap();
    let goal = ((node + rm.n_nodes() / 2) % rm.n_nodes()).to_string();
    let camera = format!("frames:{}", d("frames"));
    let base = [
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene,
        "--goal",
        &goal,
        "--camera",
        &camera,
    ];
    let with = |extra: &[&str]| -> Vec<String> {
        base.iter().chain(extra).map(|s| (*s).to_owned()).collect()
    };
    let args = with(&[
        "--detector",
        model.to_str().unwrap(),
        "--dry-run",
        "--dry-run-secs",
        "2",
        "--log",
        &d("dry.csv"),
    ]);
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = ok(&argv);
    assert!(
        out.contains("planned") && out.contains("held back"),
        "{out}"
    );
    let csv = std::fs::read_to_string(d("dry.csv")).unwrap();
    assert!(
        csv.starts_with("t_secs,waypoint") && csv.lines().count() > 5,
        "{csv}"
    );

    // Without a detector, without --dry-run on the simulated arm, with a
    // recording that is not there: refused with the reason.
    let args = with(&["--dry-run"]);
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let e = fails(&argv);
    assert!(e.contains("--detector"), "{e}");
    let args = with(&["--detector", model.to_str().unwrap()]);
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let e = fails(&argv);
    assert!(e.contains("--dry-run"), "{e}");
    let missing = format!("video:{}", d("nope.avi"));
    let e = fails(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene,
        "--goal",
        &goal,
        "--camera",
        &missing,
        "--detector",
        model.to_str().unwrap(),
        "--dry-run",
    ]);
    assert!(e.contains("nope.avi"), "{e}");

    // A detector that sees nothing: the run says so and sends nothing.
    let blank = dir.path().join("blank");
    write_frames(&blank, &draw(&[]), 40);
    let camera = format!("frames:{}", blank.display());
    let e = fails(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene,
        "--goal",
        &goal,
        "--camera",
        &camera,
        "--detector",
        model.to_str().unwrap(),
        "--dry-run",
    ]);
    assert!(e.contains("never found every keypoint"), "{e}");

    // Two keypoints occluded: the tracker fills them from the roadmap's
    // states and the run goes on; without it, the run cannot start.
    let occluded = dir.path().join("occluded");
    write_frames(&occluded, &draw_hiding(&points, &[4, 7]), 60);
    let camera = format!("frames:{}", occluded.display());
    let args = [
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene,
        "--goal",
        &goal,
        "--camera",
        &camera,
        "--detector",
        model.to_str().unwrap(),
        "--dry-run",
        "--dry-run-secs",
        "1",
    ];
    let out = ok(&args);
    assert!(out.contains("planned"), "{out}");
    let mut raw = args.to_vec();
    raw.push("--no-track");
    let e = fails(&raw);
    assert!(e.contains("never found every keypoint"), "{e}");

    // The pixel path on the simulator: rendered frames, the fixture
    // detector, the tracker, the servo; judged from ground truth. A smoke
    // run on one pair (success rates are measured in the study, not here).
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector/panda-sim.pt");
    let run = app(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene,
        "--start",
        "50",
        "--goal",
        "400",
        "--camera",
        "sim-rgb",
        "--detector",
        fixture.to_str().unwrap(),
        "--json",
        &d("rgb.json"),
    ]);
    // The exit code says whether the goal was reached.
    let out = String::from_utf8_lossy(&run.stdout).into_owned();
    assert_eq!(run.status.success(), out.contains("\nsuccess"), "{out}");
    // Reaching the goal on detected keypoints is not yet reliable (see
    // docs/benchmarks.md); what must hold is that the loop runs on them:
    // an outcome, and waypoints reached on what the detector sees.
    assert!(out.contains("seeing through the rendered camera"), "{out}");
    assert!(
        out.contains("\nsuccess") || out.contains("\nfailure"),
        "{out}"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("rgb.json")).unwrap()).unwrap();
    let reached = v["waypoints_reached"].as_u64().unwrap();
    assert!(
        reached >= 1,
        "no waypoint reached on detected keypoints: {out}"
    );
    let e = fails(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene,
        "--start",
        "50",
        "--goal",
        "400",
        "--camera",
        "sim-rgb",
    ]);
    assert!(e.contains("--detector"), "{e}");

    // Ctrl-C mid-run: the command stops the robot and says so (exit 130).
    // A long recording: one frame, linked 3,000 times (inside the folder:
    // a link that leads out of it is refused).
    let long = dir.path().join("long");
    std::fs::create_dir_all(&long).unwrap();
    let first = long.join("f00000.png");
    std::fs::copy(dir.path().join("frames/f0000.png"), &first).unwrap();
    for i in 1..3000 {
        std::os::unix::fs::symlink(&first, long.join(format!("f{i:05}.png"))).unwrap();
    }
    let camera = format!("frames:{}", long.display());
    let mut child = Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args([
            "run",
            "--roadmap",
            &d("image.kspr"),
            "--scene",
            scene,
            "--goal",
            &goal,
            "--camera",
            &camera,
            "--detector",
            model.to_str().unwrap(),
            "--dry-run",
            "--dry-run-secs",
            "3000",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Wait for the control loop to start (the handler is in place by then).
    let mut stdout = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    std::io::BufRead::read_line(&mut stdout, &mut line).unwrap();
    assert!(line.contains("planned"), "{line}");
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(
        err.contains("interrupted by Ctrl-C") && err.contains("stopped"),
        "{err}"
    );
}

/// Collection on a Franka arm (franka-sim) watched by a recorded camera:
/// the arm sweeps through the streaming interface, the detector gives the
/// keypoints, the encoders the turnarounds, and the dataset says where it
/// came from. Needs feature `franka` and `KSPACE_FRANKA_SIM_PYTHON`.
#[cfg(feature = "franka")]
#[test]
fn collection_on_a_franka_arm_with_a_recorded_camera() {
    let _serial = serial();
    use kspace_types::KeypointCamera;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let log = root.join("target/franka-sim-collect.log");
    let Some(server) = hal_panda::FrankaSim::from_env("collection_on_a_franka_arm", &root, &log)
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // What the simulated camera sees at its default pose, as dots.
    let mut sim =
        kspace_sim::panda::SimPanda::new(kspace_sim::panda::SimConfig::default()).unwrap();
    let points: Vec<[f64; 2]> = sim
        .capture()
        .unwrap()
        .keypoints_px
        .into_iter()
        .map(Option::unwrap)
        .collect();
    // One frame, linked 200 times inside the folder (a link that leads
    // out of a recording's folder is refused).
    let frames = dir.path().join("frames");
    write_frames(&frames, &draw(&points), 1);
    for i in 1..200 {
        std::os::unix::fs::symlink(
            frames.join("f0000.png"),
            frames.join(format!("f{i:04}.png")),
        )
        .unwrap();
    }
    let model = dir.path().join("palette.pt");
    palette_detector(&model);
    let out = dir.path().join("ds");
    let host = format!("franka:{}", server.host());
    let camera = format!("frames:{}", frames.display());
    // franka-sim starts at joints 2, 4, 6 = 0, -1.57, 1.57.
    let text = ok(&[
        "dataset",
        "collect",
        "--robot",
        &host,
        "--camera",
        &camera,
        "--detector",
        model.to_str().unwrap(),
        "--small",
        "--frames",
        "45",
        "--subsample",
        "1",
        "--sweep-ranges",
        "-0.1:0.3,-1.7:-1.4,1.5:1.8",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(text.contains("collected 45 frames"), "{text}");
    let info = ok(&["dataset", "info", out.to_str().unwrap()]);
    assert!(info.contains("keypoints 9"), "{info}");
    let sum = std::fs::read_to_string(out.join("summary.txt")).unwrap();
    assert!(sum.contains("kept 45"), "{sum}");
    // The encoders saw joint 6 sweep its range (0.3 rad/s from 1.57 rad,
    // turning at 1.5 and 1.8 rad).
    let json = dir.path().join("ds.json");
    ok(&[
        "dataset",
        "export",
        out.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ]);
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let frames = v["frames"].as_array().unwrap();
    let q6 = |f: &serde_json::Value| f["joints_rad"][5].as_f64().unwrap();
    let q: Vec<f64> = frames.iter().map(q6).collect();
    let (lo, hi) = q
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!((q[0] - 1.57).abs() < 0.01, "joint 6 started at {}", q[0]);
    // A slow detector stretches the control period, and the arm overshoots
    // the range by up to speed x period before it turns: allow for it.
    assert!(
        hi - lo > 0.2 && lo > 1.3 && hi < 2.0,
        "joint 6 swept {lo}..{hi}: {q:?}"
    );
    let turns = q
        .windows(3)
        .filter(|w| (w[1] - w[0]) * (w[2] - w[1]) < 0.0)
        .count();
    assert!(turns >= 2, "joint 6 turned {turns} times: {q:?}");
    let log = std::fs::read_to_string(&log).unwrap_or_default();
    assert!(!log.contains("motion limit violated"), "{log}");
}

/// `detector data` writes labelled renders; `detector detect` with the
/// fixture model finds the labelled keypoints in them.
#[test]
fn detector_data_and_detect_agree_with_the_labels() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let out = ok(&[
        "detector",
        "data",
        "--out",
        data.to_str().unwrap(),
        "--frames",
        "4",
        "--occluders",
        "0",
    ]);
    assert!(out.contains("rendered 4 labelled images"), "{out}");
    let labels: serde_json::Value =
        serde_json::from_slice(&std::fs::read(data.join("labels.json")).unwrap()).unwrap();
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector/panda-sim.pt");
    let json = dir.path().join("found.json");
    let images: Vec<String> = (0..4)
        .map(|i| {
            data.join(format!("images/{i:06}.png"))
                .display()
                .to_string()
        })
        .collect();
    let mut args = vec![
        "detector",
        "detect",
        "--model",
        fixture.to_str().unwrap(),
        "--json",
        json.to_str().unwrap(),
    ];
    args.extend(images.iter().map(String::as_str));
    ok(&args);
    let found: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let (mut close, mut total) = (0, 0);
    for (img, lab) in found
        .as_array()
        .unwrap()
        .iter()
        .zip(labels["images"].as_array().unwrap())
    {
        for (f, l) in img["keypoints"]
            .as_array()
            .unwrap()
            .iter()
            .zip(lab["keypoints"].as_array().unwrap())
        {
            total += 1;
            if let (Some(px), Some(l)) = (f.get("px"), l.as_array()) {
                let (dx, dy) = (
                    px[0].as_f64().unwrap() - l[0].as_f64().unwrap(),
                    px[1].as_f64().unwrap() - l[1].as_f64().unwrap(),
                );
                if dx.hypot(dy) < 5.0 {
                    close += 1;
                }
            }
        }
    }
    assert!(
        close * 10 >= total * 8,
        "{close} of {total} keypoints found within 5 px"
    );
    // A missing image is a clear error.
    let e = fails(&[
        "detector",
        "detect",
        "--model",
        fixture.to_str().unwrap(),
        "/nonexistent.png",
    ]);
    assert!(e.contains("nonexistent.png"), "{e}");

    // A chain fitted to these labels for a copy of the model is written
    // beside it and belongs to it; a negative margin is refused.
    let on_data = |cmd: &str, model: &Path, extra: &[&str]| -> Vec<String> {
        let mut v = vec!["detector".to_owned(), cmd.to_owned(), "--model".to_owned()];
        v.push(model.display().to_string());
        v.extend(["--data".to_owned(), data.display().to_string()]);
        v.extend(extra.iter().map(|s| (*s).to_owned()));
        v
    };
    fn strs(v: &[String]) -> Vec<&str> {
        v.iter().map(String::as_str).collect()
    }
    let copy = dir.path().join("copy.pt");
    std::fs::copy(&fixture, &copy).unwrap();
    let out = ok(&strs(&on_data("chain", &copy, &[])));
    assert!(
        out.contains("elbow - forearm") && out.contains("(4 images)"),
        "{out}"
    );
    let d = kspace_vision::TorchDetector::load(&copy, 9, [640, 480]).unwrap();
    assert_eq!(d.chain().map(|c| c.n_images), Some(4));
    let e = fails(&strs(&on_data("chain", &copy, &["--margin-px=-1"])));
    assert!(e.contains("margin"), "{e}");

    // Measured on the same images: most found, with and without the chain.
    for (extra, peaks) in [
        (&[][..], "keypoint chain"),
        (&["--no-chain"][..], "highest"),
    ] {
        let out = ok(&strs(&on_data("measure", &fixture, extra)));
        assert!(out.contains("4 images") && out.contains(peaks), "{out}");
        let pct: f64 = out
            .split("found within 10 px: ")
            .nth(1)
            .and_then(|r| r.split(['(', ' ']).nth(4))
            .and_then(|p| p.parse().ok())
            .unwrap_or_else(|| panic!("no share in {out}"));
        assert!(pct >= 80.0, "{out}");
    }
    let e = fails(&strs(&on_data("measure", &fixture, &["--within-px", "0"])));
    assert!(e.contains("--within-px"), "{e}");
}

/// `scene detect` on rendered frames: a box in front of the arm becomes a
/// polygon covering the box's true image region (the hull of its projected
/// corners) with IoU >= 0.95.
#[test]
fn scene_detect_finds_a_rendered_box() {
    let _serial = serial();
    use kspace_sim::panda::render::{RenderConfig, Renderer, WorldBox};
    let dir = tempfile::tempdir().unwrap();
    let sim = kspace_sim::panda::SimPanda::new(kspace_sim::panda::SimConfig::default()).unwrap();
    let q = sim.ground_truth().q_rad;
    let camera = kspace_sim::panda::default_camera();
    let the_box = WorldBox {
        center_m: [0.75, -0.4, 0.3],
        half_extents_m: [0.08, 0.08, 0.1],
        rgb: [40, 160, 60],
    };
    let empty = Renderer::new(camera.clone(), RenderConfig::default()).unwrap();
    let boxed = empty.with_config(RenderConfig {
        boxes: vec![the_box.clone()],
        seed: 9,
        ..RenderConfig::default()
    });
    let save = |f: &Frame, name: &str| {
        let p = dir.path().join(name);
        let mat = hal_panda::frame_to_bgr(f).unwrap();
        opencv::imgcodecs::imwrite_def(p.to_str().unwrap(), &mat).unwrap();
        p.display().to_string()
    };
    let e = save(&empty.render(0, 0.0, &q, &[0.0; 7]), "empty.png");
    let f = save(&boxed.render(1, 0.0, &q, &[0.0; 7]), "frame.png");
    let out = dir.path().join("scene.json");
    // The light differs between the two frames, which shades the arm
    // differently: the detector finds the arm, and its band is ignored.
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/detector/panda-sim.pt");
    let text = ok(&[
        "scene",
        "detect",
        "--frame",
        &f,
        "--empty",
        &e,
        "--out",
        out.to_str().unwrap(),
        "--detector",
        fixture.to_str().unwrap(),
    ]);
    assert!(
        text.contains("found 1 obstacles"),
        "{text}{}",
        std::fs::read_to_string(&out).unwrap_or_default()
    );
    let scene = collision_polygon::Scene::load(&out).unwrap();
    let collision_polygon::Shape::Polygon { points } = &scene.obstacles[0].shape else {
        panic!("a polygon");
    };
    // The truth: the hull of the box's corners, projected.
    let c = the_box.center_m;
    let e3 = the_box.half_extents_m;
    let corners: Vec<[f64; 2]> = (0..8)
        .map(|i| {
            let p = nalgebra::Point3::new(
                c[0] + if i & 1 == 0 { -e3[0] } else { e3[0] },
                c[1] + if i & 2 == 0 { -e3[1] } else { e3[1] },
                c[2] + if i & 4 == 0 { -e3[2] } else { e3[2] },
            );
            camera.project(&p).unwrap()
        })
        .collect();
    let truth = collision_polygon::geometry::convex_hull(&corners);
    let inside = |poly: &[[f64; 2]], x: f64, y: f64| {
        let mut sign = 0.0;
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let cross = (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]);
            if cross.abs() < 1e-12 {
                continue;
            }
            if sign == 0.0 {
                sign = cross.signum();
            } else if cross.signum() != sign {
                return false;
            }
        }
        true
    };
    let (mut inter, mut union) = (0, 0);
    for y in 0..480 {
        for x in 0..640 {
            let (px, py) = (f64::from(x) + 0.5, f64::from(y) + 0.5);
            let (a, b) = (inside(points, px, py), inside(&truth, px, py));
            inter += usize::from(a && b);
            union += usize::from(a || b);
        }
    }
    let iou = inter as f64 / union as f64;
    eprintln!("IoU {iou:.3} over {union} pixels");
    assert!(iou >= 0.95, "IoU {iou}");
}

/// `detector make` renders and trains once, writes its recipe, reuses the
/// model while the recipe matches, and trains again when a setting
/// changes; the shipped detector's recipe matches the current renderer
/// (so the demo reuses it, and a renderer change shows here first).
#[test]
fn detector_make_reuses_a_model_while_its_recipe_matches() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("d.pt");
    let m = model.to_str().unwrap();
    let args = [
        "detector",
        "make",
        "--out",
        m,
        "--frames",
        "12",
        "--epochs",
        "1",
        "--threads",
        "1",
    ];
    let out = ok(&args);
    assert!(out.contains("rendered 12 labelled images"), "{out}");
    let recipe = dir.path().join("d.recipe.json");
    assert!(recipe.exists() && dir.path().join("d.report.json").exists());
    let stamp = std::fs::metadata(&model).unwrap().modified().unwrap();
    let again = app(&args);
    assert!(again.status.success());
    let said = String::from_utf8_lossy(&again.stderr);
    assert!(said.contains("reusing"), "{said}");
    assert_eq!(
        std::fs::metadata(&model).unwrap().modified().unwrap(),
        stamp
    );
    // A model made before there were chains gets one when it is reused.
    let chain = dir.path().join("d.chain.json");
    assert!(chain.exists());
    std::fs::remove_file(&chain).unwrap();
    let again = app(&args);
    assert!(again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("no keypoint chain") && chain.exists());
    assert_eq!(
        std::fs::metadata(&model).unwrap().modified().unwrap(),
        stamp
    );
    // Another seed is another recipe.
    let mut other = args.to_vec();
    other.extend(["--data-seed", "9"]);
    let out = ok(&other);
    assert!(out.contains("rendered 12 labelled images"), "{out}");
    // Another learning-rate schedule, or another network, is another
    // recipe: trained again and recorded.
    let trains_again_and_records = |flag: &str, value: &str, field: &str| {
        let mut changed = args.to_vec();
        changed.extend([flag, value]);
        let out = ok(&changed);
        assert!(out.contains("rendered 12 labelled images"), "{out}");
        let written = std::fs::read_to_string(&recipe).unwrap();
        assert!(written.contains(field), "{written}");
    };
    trains_again_and_records("--lr-schedule", "cosine", r#""lr_schedule": "cosine""#);
    trains_again_and_records("--net", "pyramid", r#""net": "pyramid""#);
    // An unknown schedule is refused.
    let mut bad = args.to_vec();
    bad.extend(["--lr-schedule", "step"]);
    let refused = app(&bad);
    assert!(!refused.status.success());
    assert!(
        String::from_utf8_lossy(&refused.stderr).contains("constant or cosine"),
        "{}",
        String::from_utf8_lossy(&refused.stderr)
    );
    // A recipe that vouches for another renderer is not trusted.
    let text = std::fs::read_to_string(&recipe).unwrap();
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let fp = v["renderer_fingerprint"].as_str().unwrap().to_owned();
    std::fs::write(&recipe, text.replace(&fp, "0000000000000000")).unwrap();
    let out = ok(&other);
    assert!(out.contains("rendered 12 labelled images"), "{out}");

    // The shipped detector was made by this renderer.
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let shipped: serde_json::Value = serde_json::from_slice(
        &std::fs::read(root.join("fixtures/detector/panda-sim.recipe.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(
        shipped["renderer_fingerprint"].as_str().unwrap(),
        fp,
        "the renderer changed since fixtures/detector/panda-sim.pt was trained: retrain it (fixtures/detector/README.md)"
    );
    // Its keypoint chain belongs to it.
    let d = kspace_vision::TorchDetector::load(
        &root.join("fixtures/detector/panda-sim.pt"),
        9,
        [640, 480],
    )
    .unwrap();
    assert!(
        d.chain().is_some(),
        "fixtures/detector/panda-sim.chain.json does not belong to the shipped model: fit it again (fixtures/detector/README.md)"
    );
}

/// Fully saturated, full-value RGB of `hue_deg`.
fn hue_rgb(hue_deg: f64) -> [u8; 3] {
    let h = hue_deg.rem_euclid(360.0) / 60.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [r, g, b].map(|v: f64| (v * 255.0).round() as u8)
}

/// Marker k's hue: nine hues 40 degrees apart.
fn marker_hue(k: usize) -> f64 {
    40.0 * k as f64
}

/// Dots of radius 3 px at `points`, keypoint k in hue `marker_hue(k)`, on
/// a grey background.
fn draw_markers(points: &[[f64; 2]]) -> Frame {
    dots(points, &[], 90, |k| hue_rgb(marker_hue(k)))
}

/// Marker settings for the first `n` hues, each +-15 degrees.
fn marker_settings(path: &Path, n: usize) {
    let keypoints: Vec<serde_json::Value> = (0..n)
        .map(|k| {
            let h = marker_hue(k);
            serde_json::json!({
                "hue_deg": [(h - 15.0).rem_euclid(360.0), h + 15.0],
                "min_saturation": 0.5,
                "min_value": 0.5,
            })
        })
        .collect();
    let json = serde_json::json!({ "keypoints": keypoints });
    std::fs::write(path, serde_json::to_string_pretty(&json).unwrap()).unwrap();
}

/// Parses `robot check`'s "keypoint k: (x, y) confidence c" lines.
fn checked_keypoints(out: &str) -> Vec<[f64; 2]> {
    out.lines()
        .filter_map(|l| l.strip_prefix("keypoint "))
        .map(|l| {
            let (_, rest) = l.split_once(": (").expect("a found keypoint");
            let (xy, _) = rest.split_once(')').unwrap();
            let (x, y) = xy.split_once(", ").unwrap();
            [x.parse().unwrap(), y.parse().unwrap()]
        })
        .collect()
}

#[test]
fn an_arm_wearing_colour_markers_is_seen_and_planned_for_with_a_settings_file() {
    let _serial = serial();
    let dir = tempfile::tempdir().unwrap();
    let d = |p: &str| dir.path().join(p).display().to_string();
    let rm = Roadmap::<Sample>::load(&support::small_image_roadmap(dir.path())).unwrap();
    let node = spread_node(&rm);
    let points: Vec<[f64; 2]> = rm.nodes()[node].image.points().collect();
    write_frames(&dir.path().join("frames"), &draw_markers(&points), 60);
    marker_settings(&dir.path().join("markers.json"), points.len());
    let camera = format!("frames:{}", d("frames"));
    let markers = d("markers.json");

    // `robot check` reports each marker where it was drawn.
    let out = ok(&[
        "robot",
        "check",
        "--camera",
        &camera,
        "--detector",
        &markers,
    ]);
    let seen = checked_keypoints(&out);
    assert_eq!(seen.len(), points.len(), "{out}");
    for (k, (s, p)) in seen.iter().zip(&points).enumerate() {
        let err = (s[0] - p[0]).hypot(s[1] - p[1]);
        assert!(err < 0.8, "keypoint {k}: seen {s:?}, drawn {p:?}\n{out}");
    }

    // A dry run plans from the markers it sees.
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/scenes/rectangle.json");
    let goal = ((node + rm.n_nodes() / 2) % rm.n_nodes()).to_string();
    let out = ok(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        scene.to_str().unwrap(),
        "--goal",
        &goal,
        "--camera",
        &camera,
        "--detector",
        &markers,
        "--dry-run",
        "--dry-run-secs",
        "1",
    ]);
    assert!(out.contains("planned"), "{out}");

    // Settings for eight markers on a nine-keypoint arm: refused.
    marker_settings(&dir.path().join("eight.json"), 8);
    let e = fails(&[
        "robot",
        "check",
        "--camera",
        &camera,
        "--detector",
        &d("eight.json"),
    ]);
    assert!(e.contains("describes 8 markers"), "{e}");
}
