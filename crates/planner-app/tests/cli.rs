//! The command line end to end on a small simulated dataset: collect,
//! roadmaps, plan, run; and clear errors for bad input.

use std::path::Path;
use std::process::{Command, Output};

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
        "planner-app {args:?} failed:\n{}",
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

fn scene(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scenes")
        .join(format!("{name}.json"))
        .display()
        .to_string()
}

#[test]
fn collect_build_plan_run_and_export() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let out = ok(&["dataset", "collect", "--small", "--out", &d("ds"), "--json"]);
    assert!(
        out.contains("roadmap nodes") && out.contains("tool_tip"),
        "{out}"
    );
    let info = ok(&["dataset", "info", &d("ds")]);
    assert!(info.contains("keypoints 9"), "{info}");
    // The paper's lagging arm: the summary measures the labels' noise.
    let out = ok(&[
        "dataset",
        "collect",
        "--small",
        "--frames",
        "600",
        "--sim-profile",
        "paper",
        "--out",
        &d("ds-paper"),
    ]);
    assert!(out.contains("label noise, commanded - executed"), "{out}");
    let e = fails(&[
        "dataset",
        "collect",
        "--small",
        "--sim-profile",
        "real",
        "--out",
        &d("x"),
    ]);
    assert!(e.contains("unknown simulator profile"), "{e}");
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("ds/dataset.json")).expect("json")).expect("parse");
    assert_eq!(v["keypoints"].as_array().map(Vec::len), Some(9));

    for metric in ["image", "joint"] {
        let out = ok(&[
            "roadmap",
            "build",
            "--dataset",
            &d("ds"),
            "--metric",
            metric,
            "--out",
            &d(&format!("{metric}.kspr")),
        ]);
        assert!(out.contains("1 connected component"), "{out}");
    }
    ok(&[
        "roadmap",
        "export",
        &d("image.kspr"),
        "--json",
        &d("image.json"),
    ]);
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("image.json")).expect("json")).expect("parse");
    assert_eq!(v["metric"], "image");
    assert!(v["nodes"][0]["joints_rad"].is_array());

    let out = ok(&[
        "plan",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene("rectangle"),
        "--start",
        "3",
        "--goal",
        "400",
        "--out",
        &d("path.json"),
        "--png",
        &d("plan.png"),
    ]);
    assert!(out.contains("waypoints"), "{out}");
    let path: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("path.json")).expect("path")).expect("parse");
    assert_eq!(path["waypoints"][0]["node"], 3);
    assert!(path["planning_secs"].as_f64().is_some());
    assert!(std::fs::metadata(d("plan.png")).expect("png").len() > 1000);

    // The arm's width: measured from the small dataset's poses, then the
    // same plan with a far too wide arm finds the start in collision.
    let out = ok(&["dataset", "body-width", &d("ds"), "--frames", "20"]);
    let flag = out
        .lines()
        .find_map(|l| l.strip_prefix("--body-radii-px "))
        .expect("the flag to pass on");
    assert_eq!(flag.split(',').count(), 8, "{out}");
    assert!(
        flag.split(',')
            .all(|r| r.parse::<f64>().is_ok_and(|r| r > 0.0)),
        "{out}"
    );
    let plan_with = |radii: &str| {
        let wide = d("wide.json");
        let rm = d("image.kspr");
        let sc = scene("rectangle");
        app(&[
            "plan",
            "--roadmap",
            &rm,
            "--scene",
            &sc,
            "--start",
            "3",
            "--goal",
            "400",
            "--out",
            &wide,
            "--body-radii-px",
            radii,
        ])
    };
    let measured = plan_with(flag);
    let wide = plan_with("400,400,400,400,400,400,400,400");
    assert!(
        !wide.status.success(),
        "a 400 px arm cannot clear the box (the measured one: {})",
        measured.status
    );
    let bad = plan_with("5,-1");
    assert!(!bad.status.success());
    assert!(
        String::from_utf8_lossy(&bad.stderr).contains("body radius"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );

    // A state file as the goal.
    let goal = serde_json::json!({"keypoints": path["waypoints"].as_array().expect("array").last().expect("last")["keypoints"]});
    std::fs::write(d("goal.json"), goal.to_string()).expect("write");
    ok(&[
        "plan",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        "3",
        "--goal",
        &d("goal.json"),
        "--out",
        &d("path2.json"),
    ]);

    let out = ok(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene("rectangle"),
        "--start",
        "3",
        "--goal",
        "400",
        "--log",
        &d("run.csv"),
        "--json",
        &d("run.json"),
        "--png",
        &d("run.png"),
        "--plot",
        &d("run-plot.png"),
    ]);
    // `ok` required exit status 0: the goal was reached, and said so.
    assert!(out.contains("success") && !out.contains("failure"), "{out}");
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("run.json")).expect("json")).expect("parses");
    assert_eq!(run["success"], true, "{run}");
    let csv = std::fs::read_to_string(d("run.csv")).expect("csv");
    assert!(csv.starts_with("t_secs,waypoint,error_px") && csv.lines().count() > 50);
    // The error plot is a picture of the chart's size.
    let plot = std::fs::read(d("run-plot.png")).expect("the plot");
    assert!(plot.starts_with(b"\x89PNG"), "not a PNG");
    let (w, h) = (
        u32::from_be_bytes(plot[16..20].try_into().expect("4 bytes")),
        u32::from_be_bytes(plot[20..24].try_into().expect("4 bytes")),
    );
    assert_eq!((w, h), (720, 420));
    // The simulator's true joint angles ride along, named as ground truth,
    // and follow the commanded velocities (a step's truth is after its
    // command).
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (q0, v0) = (col("true_q0_rad"), col("qdot0_rad_s"));
    let rows: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| {
            l.split(',')
                .map(|v| v.parse().unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let moved: f64 = rows.windows(2).map(|w| w[1][q0] - w[0][q0]).sum();
    let commanded: f64 = rows.iter().skip(1).map(|r| r[v0] * 0.1).sum();
    assert!(
        (moved - commanded).abs() < 0.05 + 0.1 * commanded.abs(),
        "joint 0 moved {moved} rad, commanded {commanded} rad"
    );
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("run.json")).expect("json")).expect("parse");
    assert!(run["metrics"]["execution_secs"].as_f64().is_some());

    // A path that does not end at --goal is refused before anything moves.
    let mut bad = path.clone();
    let last = bad["waypoints"]
        .as_array_mut()
        .expect("waypoints")
        .last_mut()
        .expect("a waypoint");
    for p in last["keypoints"].as_array_mut().expect("keypoints") {
        p[0] = serde_json::json!(p[0].as_f64().expect("x") + 150.0);
    }
    std::fs::write(d("bad_path.json"), bad.to_string()).expect("write");
    let e = fails(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        "3",
        "--goal",
        "400",
        "--path",
        &d("bad_path.json"),
    ]);
    assert!(e.contains("does not end at goal node 400"), "{e}");

    // A run that fails says so in its exit code, and still writes what it
    // did: the path, planned without obstacles, followed through a disc
    // on the tool tip's middle waypoint.
    let waypoints = path["waypoints"].as_array().expect("waypoints");
    let middle = &waypoints[waypoints.len() / 2]["keypoints"];
    let tip = middle.as_array().and_then(|k| k.last()).expect("a tip");
    std::fs::write(
        d("blocked.json"),
        serde_json::json!({
            "image_size": [640, 480],
            "safety_margin_px": 0,
            "obstacles": [{"type": "circle", "center": tip, "radius": 30.0}]
        })
        .to_string(),
    )
    .expect("write");
    let e = fails(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &d("blocked.json"),
        "--start",
        "3",
        "--goal",
        "400",
        "--path",
        &d("path.json"),
        "--json",
        &d("bad_run.json"),
    ]);
    assert!(e.contains("the run failed") && e.contains("touched"), "{e}");
    let run: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("bad_run.json")).expect("json")).expect("parse");
    assert_eq!(run["success"], false);
}

#[test]
fn bad_input_is_a_clear_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let e = fails(&["dataset", "info", &d("missing")]);
    assert!(e.contains("missing") && e.starts_with("error:"), "{e}");
    // The cause is said once, not again after a message that ends with it.
    assert_eq!(e.matches("os error 2").count(), 1, "{e}");
    std::fs::write(d("junk.kspr"), b"KSPRMAP\0garbage").expect("write");
    let e = fails(&["roadmap", "info", &d("junk.kspr")]);
    assert!(e.contains("junk.kspr"), "{e}");
    // A small collection of 800 frames into `out`, with `extra` flags.
    let collect = |out: &str, extra: &[&str]| {
        let out = d(out);
        let mut args = vec![
            "dataset", "collect", "--small", "--frames", "800", "--out", &out,
        ];
        args.extend_from_slice(extra);
        ok(&args)
    };
    collect("ds", &[]);
    // An image roadmap of `ds`, k = 8, with `extra` flags, into `out`.
    let build = |ds: &str, extra: &[&str], out: &str| {
        let (ds, out) = (d(ds), d(out));
        let mut args = vec![
            "roadmap",
            "build",
            "--dataset",
            &ds,
            "--metric",
            "image",
            "--k",
            "8",
            "--out",
            &out,
        ];
        args.extend_from_slice(extra);
        app(&args)
    };
    let out = build("ds", &[], "rm.kspr");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A thinned roadmap keeps fewer nodes; a distance that is no distance
    // is refused.
    let nodes = |info: &str| -> usize {
        info.split(" nodes")
            .next()
            .and_then(|s| s.rsplit(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("a node count in {info}"))
    };
    let build_thinned = |px: &str| build("ds", &[&format!("--thin-px={px}")], "thin.kspr");
    let out = build_thinned("20");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("thinned"));
    let (all, thinned) = (
        nodes(&ok(&["roadmap", "info", &d("rm.kspr")])),
        nodes(&ok(&["roadmap", "info", &d("thin.kspr")])),
    );
    assert!(thinned < all && thinned > 8, "{thinned} of {all}");
    for bad in ["0", "-3", "NaN"] {
        let out = build_thinned(bad);
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && e.contains("positive"),
            "{bad}: {e}"
        );
    }
    // Every frame a node: the build says the nodes lie densely (the
    // default dataset's do not).
    collect("dense", &["--subsample", "1"]);
    for (ds, dense) in [("ds", false), ("dense", true)] {
        let out = build(ds, &[], "hint.kspr");
        let e = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{e}");
        assert_eq!(e.contains("--thin-px 15"), dense, "{ds}: {e}");
    }
    // A reader that goes away (`dataset info D | head -1`) ends the
    // command quietly, status 0, not with a panic.
    let mut child = Command::new(env!("CARGO_BIN_EXE_planner-app"))
        .args(["dataset", "info", &d("ds")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawns");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("waits");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success() && !stderr.contains("panicked"),
        "{stderr}"
    );

    // Outputs never replace the command's inputs, nor anything that is not
    // a regular file; what was there is left as it was.
    let before = std::fs::read(d("ds/dataset.kspd")).expect("read");
    let e = fails(&[
        "dataset",
        "export",
        &d("ds"),
        "--json",
        &d("ds/./dataset.kspd"),
    ]);
    assert!(e.contains("is the input"), "{e}");
    assert_eq!(std::fs::read(d("ds/dataset.kspd")).expect("read"), before);
    let e = fails(&["roadmap", "export", &d("rm.kspr"), "--json", &d("rm.kspr")]);
    assert!(e.contains("is the input"), "{e}");
    let e = fails(&[
        "plan",
        "--roadmap",
        &d("rm.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        "0",
        "--goal",
        "1",
        "--out",
        &d("p-null.json"),
        "--png",
        "/dev/null",
    ]);
    assert!(
        e.contains("/dev/null") && e.contains("not a regular file"),
        "{e}"
    );
    assert!(
        !std::path::Path::new(&d("p-null.json")).exists(),
        "refused before any work"
    );
    std::fs::create_dir(d("a-folder")).expect("mkdir");
    let e = fails(&["dataset", "export", &d("ds"), "--json", &d("a-folder")]);
    assert!(e.contains("a folder"), "{e}");
    for cmd in [
        &["model", "info", "m.pt", "--keypoints", "5000"][..],
        &[
            "scene",
            "detect",
            "--frame",
            "f.png",
            "--empty",
            "e.png",
            "--out",
            "s.json",
            "--keypoints",
            "99999999999",
        ],
    ] {
        let e = fails(cmd);
        assert!(e.contains("--keypoints") && e.contains("2..=4096"), "{e}");
    }

    // k is bounded before anything is allocated, and must stay below
    // the node count.
    for (k, says) in [("5000000", "5000000"), ("999", "k = 999 needs more than")] {
        let e = fails(&[
            "roadmap",
            "build",
            "--dataset",
            &d("ds"),
            "--metric",
            "image",
            "--k",
            k,
            "--out",
            &d("huge.kspr"),
        ]);
        assert!(e.contains(says), "{e}");
    }
    assert!(!std::path::Path::new(&d("huge.kspr")).exists());
    let e = fails(&[
        "plan",
        "--roadmap",
        &d("rm.kspr"),
        "--scene",
        &scene("rectangle"),
        "--start",
        "0",
        "--goal",
        "99999",
        "--out",
        &d("p.json"),
    ]);
    assert!(e.contains("node 99999 does not exist"), "{e}");
    std::fs::write(
        d("bad-scene.json"),
        r#"{"image_size": [640, 480], "safety_margin_px": 5, "obstacles": [{"type": "star"}]}"#,
    )
    .expect("write");
    let e = fails(&[
        "plan",
        "--roadmap",
        &d("rm.kspr"),
        "--scene",
        &d("bad-scene.json"),
        "--start",
        "0",
        "--goal",
        "1",
        "--out",
        &d("p.json"),
    ]);
    assert!(e.contains("bad-scene.json") && e.contains("star"), "{e}");
    std::fs::write(d("short.json"), "[[1, 2], [3, 4]]").expect("write");
    let e = fails(&[
        "plan",
        "--roadmap",
        &d("rm.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        &d("short.json"),
        "--goal",
        "1",
        "--out",
        &d("p.json"),
    ]);
    assert!(e.contains("2 keypoints"), "{e}");
    let e = fails(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "learned",
        "--out",
        &d("l.kspr"),
    ]);
    assert!(e.contains("--model"), "{e}");
    let e = fails(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "learned",
        "--model",
        &d("nope.pt"),
        "--out",
        &d("l.kspr"),
    ]);
    assert!(e.contains("nope.pt"), "{e}");
}

#[test]
fn train_then_the_paper_experiment_end_to_end() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    ok(&["dataset", "collect", "--small", "--out", &d("ds")]);
    let out = ok(&[
        "model",
        "train",
        "--dataset",
        &d("ds"),
        "--out",
        &d("m.pt"),
        "--epochs",
        "4",
        "--batch-size",
        "128",
        "--max-pairs",
        "4000",
        "--threads",
        "1",
    ]);
    assert!(out.contains("R^2"), "{out}");
    let card: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("m.card.json")).expect("card")).expect("json");
    assert_eq!(card["input_width"], 36);
    assert_eq!(card["labels"], "commanded");
    // Labels from the joint angles the simulated encoders recorded.
    ok(&[
        "model",
        "train",
        "--dataset",
        &d("ds"),
        "--out",
        &d("executed.pt"),
        "--epochs",
        "1",
        "--max-pairs",
        "500",
        "--threads",
        "1",
        "--labels",
        "executed",
    ]);
    let card: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("executed.card.json")).expect("card"))
            .expect("json");
    assert_eq!(card["labels"], "executed");
    let info = ok(&["model", "info", &d("m.pt")]);
    assert!(
        info.contains("[B, 36]")
            && info.contains("matches its card")
            && info.contains("runs its folded weights"),
        "{info}"
    );
    assert!(out.contains("m.folded.ot"), "{out}");
    // The screened search needs the folded weights: it builds with them,
    // and without them says so.
    ok(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "learned",
        "--model",
        &d("executed.pt"),
        "--knn",
        "screened",
        "--out",
        &d("screened.kspr"),
    ]);
    std::fs::remove_file(d("executed.folded.ot")).expect("remove");
    let info = ok(&["model", "info", &d("executed.pt")]);
    assert!(info.contains("runs as TorchScript"), "{info}");
    let e = fails(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "learned",
        "--model",
        &d("executed.pt"),
        "--knn",
        "screened",
        "--out",
        &d("screened.kspr"),
    ]);
    assert!(e.contains("folded weights"), "{e}");
    let e = fails(&["model", "info", &d("m.pt"), "--keypoints", "100000000000"]);
    assert!(e.contains("--keypoints"), "{e}");
    // A model whose card belongs to another file is refused, naming both.
    let mut bytes = std::fs::read(d("m.pt")).expect("read");
    std::fs::write(d("other.pt"), &bytes).expect("write");
    std::fs::copy(d("m.card.json"), d("other.card.json")).expect("copy");
    let last = bytes.len() - 1;
    bytes[last] ^= 1;
    std::fs::write(d("other.pt"), &bytes).expect("write");
    let e = fails(&["model", "info", &d("other.pt")]);
    assert!(
        e.contains("other.card.json") && e.contains("checksum"),
        "{e}"
    );
    ok(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "learned",
        "--model",
        &d("m.pt"),
        "--out",
        &d("l.kspr"),
    ]);
    let e = fails(&[
        "plan",
        "--roadmap",
        &d("l.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        "0",
        "--goal",
        "5",
        "--out",
        &d("p.json"),
    ]);
    assert!(e.contains("--model"), "{e}");
    ok(&[
        "plan",
        "--roadmap",
        &d("l.kspr"),
        "--model",
        &d("m.pt"),
        "--scene",
        &scene("empty"),
        "--start",
        "0",
        "--goal",
        "5",
        "--out",
        &d("p.json"),
    ]);

    let scenes = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/scenes")
        .display()
        .to_string();
    let report = ok(&[
        "experiment",
        "paper",
        "--out",
        &d("exp"),
        "--dataset",
        &d("ds"),
        "--model",
        &d("m.pt"),
        "--scenes",
        &scenes,
        "--seeds",
        "2",
        "--table2-pairs",
        "10",
    ]);
    assert!(report.contains("Table VII"), "{report}");
    assert!(report.contains("Protocol: `ours`"), "{report}");
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("exp/results.json")).expect("results"))
            .expect("json");
    for key in ["meta", "table1", "table2", "cells", "trials"] {
        assert!(!r[key].is_null(), "results.json lacks {key}");
    }
    // It is what its published schema says.
    assert_matches_schema(&r, "results");
    assert_eq!(r["meta"]["seeds"], serde_json::json!([7, 8]));
    assert_eq!(r["table2"]["pairs"], 20);
    // One record per trial and method: per seed 16 + 10 trials on three
    // roadmaps, four multi-obstacle scenes with three methods, the shelf
    // with two.
    // (A scene too tight for the small dataset's poses is skipped, with
    // its reason.)
    let trials = r["trials"].as_array().expect("trials");
    let skipped: u64 = r["skipped"]
        .as_array()
        .expect("skipped")
        .iter()
        .map(|k| k["methods"].as_u64().expect("methods"))
        .sum();
    assert_eq!(trials.len() as u64 + skipped, 2 * (26 * 3 + 4 * 3 + 2));
    assert!(
        skipped <= 2 * 2,
        "only the shelf may be too tight: {}",
        r["skipped"]
    );
    for t in trials {
        for key in [
            "method", "scene", "seed", "start", "goal", "success", "collided",
        ] {
            assert!(!t[key].is_null(), "a trial record lacks {key}: {t}");
        }
        assert_eq!(t["success"] == true, t["failure"].is_null(), "{t}");
    }
    let cell = r["cells"]
        .as_array()
        .expect("cells")
        .iter()
        .find(|c| c["group"] == "obstacle_free" && c["method"] == "learned")
        .expect("the learned obstacle-free cell");
    assert_eq!(cell["trials"], 32);
    assert!(
        report.contains("Trials not drawn") == (skipped > 0),
        "{report}"
    );
    let rate = &cell["control"];
    assert!(rate["low"].as_f64() <= rate["rate"].as_f64(), "{rate}");
    assert!(
        std::fs::metadata(d("exp/figures/fig5_edge_joint_displacement.png"))
            .expect("fig5")
            .len()
            > 1000
    );
    assert!(
        std::fs::read_to_string(d("exp/report.md"))
            .expect("report")
            .contains("(766.19)")
    );

    // The ablation: the study once a step, a row each, its JSON as its
    // schema says, its chart drawn; the vision runs refused.
    let small = [
        "--dataset",
        &d("ds"),
        "--model",
        &d("m.pt"),
        "--scenes",
        &scenes,
        "--seeds",
        "1",
        "--table2-pairs",
        "2",
        "--free-trials",
        "2",
        "--obstacle-trials",
        "1",
    ];
    let e = fails(
        &[
            &["experiment", "ablation", "--out", &d("abl"), "--vision"][..],
            &small,
        ]
        .concat(),
    );
    assert!(e.contains("--vision does not apply to the ablation"), "{e}");
    let e = fails(
        &[
            &[
                "experiment",
                "ablation",
                "--out",
                &d("abl"),
                "--protocol",
                "authors",
            ][..],
            &small,
        ]
        .concat(),
    );
    assert!(
        e.contains("--protocol does not apply to the ablation"),
        "{e}"
    );
    let e = fails(&[&["experiment", "ablate", "--out", &d("abl")][..], &small].concat());
    assert!(
        e.contains("`paper`, `ablation`, `spread` and `softarm`"),
        "{e}"
    );
    let report = ok(&[&["experiment", "ablation", "--out", &d("abl")][..], &small].concat());
    assert!(report.contains("## What the intervals say"), "{report}");
    let ab: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("abl/ablation.json")).expect("ablation.json"))
            .expect("json");
    let rows = ab["rows"].as_array().expect("rows");
    let names: Vec<&str> = rows.iter().filter_map(|r| r["name"].as_str()).collect();
    assert_eq!(names.first(), Some(&"authors"));
    assert_eq!(names.len(), 13, "{names:?}");
    for r in rows {
        let all = &r["all"];
        let (l, i) = (&all["learned"], &all["image"]);
        assert_eq!(l["trials"], i["trials"], "{r}");
        let diff = all["difference"]["value"].as_f64().expect("a difference");
        let want = l["rate"].as_f64().expect("rate") - i["rate"].as_f64().expect("rate");
        assert!((diff - want).abs() < 1e-12, "{r}");
        // Every trial paired: the table's counts are the rates' counts.
        let p = &all["paired"];
        let count = |k: &str| p[k].as_u64().expect("a count");
        assert_eq!(
            count("both") + count("learned_only") + count("image_only") + count("neither"),
            l["trials"].as_u64().expect("trials"),
            "{r}"
        );
        assert_eq!(
            count("both") + count("learned_only"),
            l["successes"].as_u64().expect("successes"),
            "{r}"
        );
        assert_eq!(
            count("both") + count("image_only"),
            i["successes"].as_u64().expect("successes"),
            "{r}"
        );
        let paired = all["paired_difference"]["value"]
            .as_f64()
            .expect("a paired difference");
        assert!((paired - want).abs() < 1e-12, "{r}");
    }
    assert_matches_schema(&ab, "ablation");
    assert!(
        std::fs::metadata(d("abl/ablation.png"))
            .expect("the chart")
            .len()
            > 1000
    );

    // The spread: two trainings, each its own model, the roadmaps that do
    // not depend on the model the same in both; run again, it reuses them.
    let spread_out = d("spread");
    let spread = [
        &[
            "experiment",
            "spread",
            "--out",
            &spread_out,
            "--training-seeds",
            "2",
        ][..],
        &small,
    ]
    .concat();
    let report = ok(&spread);
    assert!(
        report.contains("| figure | of | seed 42 | seed 43 |"),
        "{report}"
    );
    let sp: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("spread/spread.json")).expect("spread.json"))
            .expect("json");
    assert_matches_schema(&sp, "spread");
    let rows = sp["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 2);
    assert_ne!(rows[0]["model_checksum"], rows[1]["model_checksum"]);
    let figure = |name: &str| {
        sp["figures"]
            .as_array()
            .expect("figures")
            .iter()
            .find(|f| f["figure"] == name)
            .unwrap_or_else(|| panic!("no figure {name}: {sp}"))
            .clone()
    };
    for name in [
        "Tables IV-V: image successes",
        "Tables IV-V: joint-space successes",
    ] {
        assert_eq!(figure(name)["sd"], 0.0, "{name} moved with the model: {sp}");
    }
    let learned = figure("Tables IV-V: learned successes");
    assert_eq!(learned["values"].as_array().map(Vec::len), Some(2));
    assert!(
        learned["min"].as_f64() <= learned["max"].as_f64(),
        "{learned}"
    );
    let again = app(&spread);
    assert!(again.status.success());
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert_eq!(stderr.matches("reusing").count(), 2, "{stderr}");
    let sp2: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d("spread/spread.json")).expect("spread.json"))
            .expect("json");
    assert_eq!(
        sp2["figures"], sp["figures"],
        "the same models gave other figures"
    );
}

/// `value` is what `docs/schemas/NAME.schema.json` says.
fn assert_matches_schema(value: &serde_json::Value, name: &str) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join(format!("../../docs/schemas/{name}.schema.json"));
    let schema: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("the schema")).expect("json");
    let validator = jsonschema::validator_for(&schema).expect("a valid schema");
    let errors: Vec<String> = validator
        .iter_errors(value)
        .take(5)
        .map(|e| e.to_string())
        .collect();
    assert!(
        errors.is_empty(),
        "{name}.json against its schema: {errors:?}"
    );
}

/// `--log-level info` logs each pipeline stage as a span with its time;
/// the default logs none; a misspelt level is refused, not taken for a
/// target that would log nothing.
#[test]
fn log_level_times_each_stage() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let out = app(&[
        "--log-level",
        "info",
        "dataset",
        "collect",
        "--small",
        "--out",
        &d("ds"),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.lines()
            .any(|l| l.contains("collect") && l.contains("close") && l.contains("time.busy")),
        "{err}"
    );
    let out = app(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "image",
        "--out",
        &d("image.kspr"),
        "--log-level",
        "info",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.lines()
            .any(|l| l.contains("roadmap_build") && l.contains("close")),
        "{err}"
    );
    let out = app(&["roadmap", "info", &d("image.kspr")]);
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("close"), "{err}");
    let e = fails(&[
        "--log-level",
        "verbose",
        "roadmap",
        "info",
        &d("image.kspr"),
    ]);
    assert!(e.contains("not a level"), "{e}");
}

/// The soft arm through collection, the learned distance, the image and
/// learned roadmaps and a plan around an obstacle drawn beside its tip;
/// its device check with the test motion; and the commands that do not
/// drive it yet refusing it by name.
#[test]
fn the_soft_arm_collects_trains_builds_and_plans() {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    let out = ok(&[
        "dataset",
        "collect",
        "--robot",
        "softarm",
        "--small",
        "--out",
        &d("ds"),
    ]);
    assert!(out.contains("frames"), "{out}");
    let info = ok(&["dataset", "info", &d("ds")]);
    // The simulator keeps the true inputs where a frame keeps joint
    // angles: benchmark ground truth.
    assert!(
        info.contains("keypoints 7") && info.contains("joint angles (benchmark only): yes"),
        "{info}"
    );
    let e = fails(&[
        "dataset",
        "collect",
        "--robot",
        "softarm",
        "--camera",
        "sim-rgb",
        "--out",
        &d("x"),
    ]);
    assert!(e.contains("markers"), "{e}");
    // Tendon inputs past the arm's range (0.03 m either way).
    let e = fails(&[
        "dataset",
        "collect",
        "--robot",
        "softarm",
        "--small",
        "--sweep-ranges",
        "-0.05:0.05,-0.02:0.02,-0.02:0.02",
        "--out",
        &d("x"),
    ]);
    assert!(e.contains("must lie within"), "{e}");
    ok(&[
        "model",
        "train",
        "--dataset",
        &d("ds"),
        "--out",
        &d("m.pt"),
        "--epochs",
        "3",
        "--max-pairs",
        "3000",
        "--threads",
        "1",
    ]);
    // `model info` takes the keypoint count from the model's card.
    let info = ok(&["model", "info", &d("m.pt")]);
    assert!(info.contains("two states of 7 keypoints"), "{info}");
    for metric in ["image", "learned"] {
        let rm = d(&format!("{metric}.kspr"));
        ok(&[
            "roadmap",
            "build",
            "--dataset",
            &d("ds"),
            "--metric",
            metric,
            "--model",
            &d("m.pt"),
            "--out",
            &rm,
        ]);
        let out = ok(&[
            "plan",
            "--roadmap",
            &rm,
            "--model",
            &d("m.pt"),
            "--scene",
            &scene("empty"),
            "--start",
            "0",
            "--goal",
            "300",
            "--out",
            &d("path.json"),
        ]);
        assert!(out.contains("waypoints"), "{metric}: {out}");
    }
    // The actuator-space roadmap (benchmark only), on the true inputs.
    ok(&[
        "roadmap",
        "build",
        "--dataset",
        &d("ds"),
        "--metric",
        "joint",
        "--out",
        &d("j.kspr"),
    ]);
    let out = ok(&["robot", "check", "--robot", "softarm", "--motion"]);
    assert!(
        out.contains("soft arm")
            && out.contains("7 markers, 7 seen")
            && out.contains("ended at rest"),
        "{out}"
    );
    // Its rendered camera, its bands found by the marker detector with
    // the fixture's settings: each near the simulator's exact marker.
    let markers = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fixtures/softarm/markers.json")
        .display()
        .to_string();
    let out = ok(&[
        "robot",
        "check",
        "--robot",
        "softarm",
        "--camera",
        "sim-rgb",
        "--detector",
        &markers,
        "--save-frame",
        &d("arm.png"),
    ]);
    let off: Vec<f64> = out
        .lines()
        .filter_map(|l| {
            l.split_once(": ")?
                .1
                .strip_suffix(" px from the simulator's own")
        })
        .map(|v| v.parse().expect("a distance"))
        .collect();
    assert!(
        out.contains("simulated soft arm, rendered")
            && off.len() == 7
            && off.iter().all(|&v| v < 3.0)
            && std::path::Path::new(&d("arm.png")).is_file(),
        "{out}"
    );
    // Placed at node 0's true inputs, servoed along the image roadmap's
    // plan, judged from the true tube: through its exact markers, then
    // through its rendered camera and the marker detector (another pair:
    // 0 to 300 runs away at its last waypoint through the rendered camera,
    // one of the failures docs/softarm.md's trials count).
    for (camera, start, goal) in [("sim", "0", "300"), ("sim-rgb", "50", "350")] {
        let detector: &[&str] = if camera == "sim" {
            &[]
        } else {
            &["--detector", &markers]
        };
        let out = ok(&[
            &["run", "--robot", "softarm", "--camera", camera],
            detector,
            &[
                "--roadmap",
                &d("image.kspr"),
                "--scene",
                &scene("empty"),
                "--start",
                start,
                "--goal",
                goal,
                "--json",
                &d("run.json"),
                "--log",
                &d("run.csv"),
            ],
        ]
        .concat());
        assert!(
            out.contains("success: reached the goal") && out.contains("judged at"),
            "{camera}: {out}"
        );
        assert_eq!(
            out.contains("seeing through the rendered camera"),
            camera == "sim-rgb",
            "{out}"
        );
        let run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(d("run.json")).expect("run.json"))
                .expect("JSON");
        assert_eq!(run["success"], true, "{camera}: {run}");
        assert_eq!(run["collided"], false, "{camera}: {run}");
        assert!(run["judged_steps"].as_u64().unwrap_or(0) > 1000, "{run}");
    }
    let e = fails(&[
        "run",
        "--robot",
        "softarm",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        "0",
        "--goal",
        "300",
        "--controller",
        "apf",
    ]);
    assert!(e.contains("adaptive servo alone"), "{e}");
    let e = fails(&[
        "run",
        "--robot",
        "softarm",
        "--detector",
        &markers,
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene("empty"),
        "--start",
        "0",
        "--goal",
        "300",
    ]);
    assert!(e.contains("add --camera sim-rgb"), "{e}");
    // The study on it, at its smallest: one pair, both groups, the three
    // roadmaps, typed records and the tables from them.
    let out = ok(&[
        "experiment",
        "softarm",
        "--dataset",
        &d("ds"),
        "--model",
        &d("m.pt"),
        "--out",
        &d("study"),
        "--seeds",
        "1",
        "--softarm-pairs",
        "1",
    ]);
    assert!(out.contains("Table I") && out.contains("Table II"), "{out}");
    let study: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d("study/softarm.json")).expect("json"))
            .expect("JSON");
    let trials = study["trials"].as_array().expect("trials");
    assert_eq!(trials.len(), 6, "{study}");
    assert_eq!(
        study["success"].as_array().map(Vec::len),
        Some(6),
        "{study}"
    );
    for t in trials {
        assert!(
            t["planned"].is_boolean() && t["success"].is_boolean(),
            "{t}"
        );
        let single = t["group"] == "single_obstacle";
        assert_eq!(t["obstacle"].is_array(), single, "{t}");
    }
    // Its pair was kept where the way-round judge gets past the disc, and
    // the pairs drawn and dropped are counted.
    assert!(study["pairs_without_way_round"].is_u64(), "{study}");
    assert!(out.contains("drawn again"), "{out}");
    assert!(std::path::Path::new(&d("study/softarm.md")).is_file());
    assert_matches_schema(&study, "softarm-study");
    // The learned distance is required, and named when it is missing.
    let e = fails(&[
        "experiment",
        "softarm",
        "--dataset",
        &d("ds"),
        "--model",
        &d("none.pt"),
        "--out",
        &d("study2"),
    ]);
    assert!(e.contains("none.pt"), "{e}");
}
