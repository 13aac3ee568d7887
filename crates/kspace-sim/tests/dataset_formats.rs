//! The binary and JSON formats: round trips, and clear errors for every
//! kind of bad file.

use std::path::Path;

use kspace_types::{ImageState, JointVector};
use proptest::prelude::*;
use sampler_dataset::{
    Dataset, DatasetError, DatasetMeta, DatasetSource, Frame, PairConfig, json, kpdg,
    training_pairs,
};

fn small() -> Dataset {
    let mut sim = kspace_sim::panda::SimCollect::small();
    sim.collect.n_frames = 400;
    sim.run(|_, _| {}).expect("collects").0
}

#[test]
fn binary_round_trip_in_a_folder() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = small();
    let file = ds.save(dir.path()).expect("saves");
    assert_eq!(file, dir.path().join("dataset.kspd"));
    let back = Dataset::load(dir.path()).expect("loads");
    assert_eq!(back, ds);
    assert_eq!(back.checksum(), ds.checksum());
}

#[test]
fn truncated_corrupt_and_foreign_files_are_named_errors() {
    let dir = tempfile::tempdir().expect("tempdir");
    let file = small().save(&dir.path().join("d.kspd")).expect("saves");
    let bytes = std::fs::read(&file).expect("read");

    let truncated = dir.path().join("truncated.kspd");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).expect("write");
    let err = Dataset::load(&truncated)
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("truncated.kspd") && err.contains("truncated"),
        "{err}"
    );

    let corrupt = dir.path().join("corrupt.kspd");
    let mut flipped = bytes.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x55;
    std::fs::write(&corrupt, &flipped).expect("write");
    let err = Dataset::load(&corrupt).expect_err("must fail").to_string();
    assert!(
        err.contains("corrupt.kspd") && err.contains("checksum"),
        "{err}"
    );

    let future = dir.path().join("future.kspd");
    let mut v = bytes.clone();
    v[8] = 99;
    std::fs::write(&future, &v).expect("write");
    let err = Dataset::load(&future).expect_err("must fail").to_string();
    assert!(err.contains("version 99"), "{err}");

    // Version 1 files embedded the simulator's configuration; they are
    // refused with both versions named.
    let old = dir.path().join("old.kspd");
    let mut v = bytes.clone();
    v[8] = 1;
    std::fs::write(&old, &v).expect("write");
    let err = Dataset::load(&old).expect_err("must fail").to_string();
    assert!(
        err.contains("version 1 ") && err.contains("reads version 2"),
        "{err}"
    );

    let foreign = dir.path().join("foreign.kspd");
    std::fs::write(&foreign, b"{\"this is\": \"json, not a dataset\"}").expect("write");
    assert!(matches!(
        Dataset::load(&foreign),
        Err(DatasetError::Container { .. })
    ));

    let missing = Dataset::load(Path::new("/no/such/dataset.kspd"))
        .expect_err("must fail")
        .to_string();
    assert!(missing.contains("/no/such/dataset.kspd"), "{missing}");
}

#[test]
fn json_round_trip_keeps_frames_camera_and_keypoint_links() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = small();
    let path = dir.path().join("d.json");
    json::export(&ds, &path).expect("exports");
    let value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    assert_eq!(value["camera"]["width"], 640);
    assert_eq!(
        value["camera"]["camera_from_world"]
            .as_array()
            .map(Vec::len),
        Some(4)
    );
    assert_eq!(value["keypoints"][3]["link"], 4);
    assert_eq!(
        value["frames"][0]["joints_rad"].as_array().map(Vec::len),
        Some(7)
    );
    let back = json::import(&path).expect("imports");
    assert_eq!(back.frames(), ds.frames());
    assert_eq!(back.node_frames(), ds.node_frames());
    assert_eq!(back.meta().camera, ds.meta().camera);
}

#[test]
fn json_with_nan_or_wrong_counts_is_rejected() {
    let dir = tempfile::tempdir().expect("tempdir");
    let ds = small();
    let path = dir.path().join("d.json");
    json::export(&ds, &path).expect("exports");
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    value["frames"][5]["keypoints"]
        .as_array_mut()
        .expect("array")
        .pop();
    std::fs::write(&path, serde_json::to_vec(&value).expect("json")).expect("write");
    let err = json::import(&path).expect_err("must fail").to_string();
    assert!(err.contains("frame 5 has 8 keypoints, expected 9"), "{err}");

    // A misspelt field is an error, not silently dropped data.
    json::export(&ds, &path).expect("exports");
    let mut value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    for f in value["frames"].as_array_mut().expect("frames") {
        let v = f
            .as_object_mut()
            .expect("object")
            .remove("velocities_rad_s")
            .expect("velocities");
        f["velocity_rad_s"] = v;
    }
    std::fs::write(&path, serde_json::to_vec(&value).expect("json")).expect("write");
    let err = json::import(&path).expect_err("must fail").to_string();
    assert!(err.contains("unknown field `velocity_rad_s`"), "{err}");
    value["frames"] = serde_json::json!([]);
    value["n_keypionts"] = serde_json::json!(9);
    std::fs::write(&path, serde_json::to_vec(&value).expect("json")).expect("write");
    let err = json::import(&path).expect_err("must fail").to_string();
    assert!(err.contains("n_keypionts"), "{err}");

    std::fs::write(
        &path,
        b"{\"format\": \"kspace-dataset\", \"version\": 1, \"frames\": [",
    )
    .expect("write");
    assert!(matches!(
        json::import(&path),
        Err(DatasetError::Json { .. })
    ));
}

/// A camera-less dataset with one far keypoint: the summary's grid covers
/// the keypoints' box with larger cells instead of allocating a cell per
/// 20 pixels of it (it panicked or asked for 250 GB), and a keypoint beyond
/// any image is refused at import.
#[test]
fn camera_less_dataset_with_a_far_keypoint() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("far.json");
    let write = |x: &str| {
        let text = format!(
            r#"{{"format": "kspace-dataset", "version": 1, "n_keypoints": 2,
                "frame_period_secs": 0.1, "moving_joints": [1, 3, 5], "node_frames": [0, 1],
                "keypoints": [{{"name": "a", "link": 4, "offset_m": [0, 0, 0]}},
                              {{"name": "b", "link": 6, "offset_m": [0, 0, 0]}}],
                "frames": [{{"run": 0, "t_secs": 0.0, "keypoints": [[{x}, 5], [3, 4]]}},
                           {{"run": 0, "t_secs": 0.1, "keypoints": [[1, 5], [3, 4]]}}]}}"#
        );
        std::fs::write(&path, text).expect("write");
    };
    for x in ["-9e5", "1e6"] {
        write(x);
        let ds = json::import(&path).expect("imports");
        let summary = sampler_dataset::DatasetSummary::of(&ds);
        // Keypoint a visits two cells of a grid over its ~1e6 px box; b one.
        let a = &summary.coverage[0];
        assert!(a.cells_visited > 0.0 && a.cells_visited < 1e-2, "{a:?}");
        assert_eq!(
            a.min_px[0].min(a.max_px[0]),
            x.parse::<f64>().unwrap().min(1.0)
        );
        assert!(summary.coverage[1].cells_visited > 0.0);
        assert!(summary.to_string().contains("keypoint"));
    }
    for x in ["1e300", "3e38", "-1.1e6"] {
        write(x);
        let err = json::import(&path).expect_err("must fail").to_string();
        assert!(err.contains("far.json") && err.contains("beyond"), "{err}");
    }
}

#[test]
fn empty_dataset_is_an_error() {
    let meta = small().meta().clone();
    assert!(
        Dataset::new(meta, vec![], vec![])
            .expect_err("must fail")
            .to_string()
            .contains("no frames")
    );
}

#[test]
fn kpdatagenerator_folder_imports_with_side_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let write =
        |name: &str, text: String| std::fs::write(dir.path().join(name), text).expect("write");
    for id in [0u32, 1, 2, 5] {
        let kps: Vec<String> = (0..10)
            .map(|k| {
                format!(
                    "[[{}, {}, {}]]",
                    100 + k * 10 + id,
                    300 - k * 20,
                    u32::from(!(id == 2 && k == 4))
                )
            })
            .collect();
        write(
            &format!("{id:06}.json"),
            format!(
                "{{\"id\": {id}, \"image_rgb\": \"{id:06}.rgb.jpg\", \"bboxes\": [], \"keypoints\": [{}]}}",
                kps.join(",")
            ),
        );
        write(
            &format!("{id:06}_vel.json"),
            "{\"velocity\": [0.1, 0.0, -0.1]}".into(),
        );
    }
    let (ds, report) = kpdg::import(dir.path(), 1.0 / 15.0, &[1, 3, 5]).expect("imports");
    assert_eq!(report.files, 4);
    assert_eq!(report.skipped_invisible, 1);
    assert_eq!(ds.frames().len(), 3);
    assert_eq!(ds.meta().n_keypoints, 10);
    // ids 0, 1 form one run; 5 starts another.
    assert_eq!(
        ds.frames().iter().map(|f| f.run).collect::<Vec<_>>(),
        vec![0, 0, 1]
    );
    let pairs = training_pairs(
        &ds,
        &PairConfig {
            reversed: false,
            ..PairConfig::default()
        },
    )
    .expect("pairs");
    assert_eq!(pairs.len(), 1);

    write(
        "000009.json",
        "{\"id\": 9, \"keypoints\": [[1, 2, 1], [3, 4, 1]]}".into(),
    );
    let err = kpdg::import(dir.path(), 1.0 / 15.0, &[1, 3, 5])
        .expect_err("must fail")
        .to_string();
    assert!(
        err.contains("000009.json") && err.contains("2 keypoints"),
        "{err}"
    );
}

fn synthetic(velocities: &[Vec<f64>], runs: &[u32]) -> Dataset {
    let meta = DatasetMeta {
        n_keypoints: 2,
        frame_period_secs: 0.1,
        moving_joints: vec![0, 1],
        camera: None,
        keypoints: vec![],
        source: DatasetSource::Imported {
            from: "test".into(),
        },
    };
    let frames = velocities
        .iter()
        .zip(runs)
        .enumerate()
        .map(|(i, (v, &run))| Frame {
            run,
            t_secs: i as f64 * 0.1,
            keypoints: ImageState::new(&[[i as f64, 0.0], [i as f64, 1.0]]).expect("valid"),
            velocities_rad_s: Some(JointVector::new(v.clone()).expect("finite")),
            joints_rad: None,
            step: i as u64,
            commanded_rad: None,
        })
        .collect();
    Dataset::new(meta, frames, vec![0]).expect("valid")
}

proptest! {
    #[test]
    fn chained_displacement_is_the_sum_of_its_steps(
        velocities in prop::collection::vec(prop::collection::vec(-2.0f64..2.0, 2), 3..40),
        breaks in prop::collection::vec(any::<bool>(), 40),
        seed in any::<u64>(),
    ) {
        let mut run = 0;
        let runs: Vec<u32> = breaks.iter().take(velocities.len()).map(|&b| { if b { run += 1; } run }).collect();
        let ds = synthetic(&velocities, &runs);
        let cfg = PairConfig { consecutive: true, chains_per_frame: 2, max_chain_steps: 8, reversed: true, seed, labels: sampler_dataset::Labels::Commanded };
        for p in training_pairs(&ds, &cfg).unwrap_or_default() {
            let (lo, hi, sign) = if p.from < p.to { (p.from, p.to, 1.0) } else { (p.to, p.from, -1.0) };
            prop_assert!(runs[lo] == runs[hi], "a pair crossed runs");
            for (k, d) in p.displacement_rad.iter().enumerate() {
                let sum: f64 = velocities[lo..hi].iter().map(|v| v[k] * 0.1).sum();
                prop_assert!((sign * sum - d).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn binary_format_round_trips(
        velocities in prop::collection::vec(prop::collection::vec(-2.0f64..2.0, 2), 1..20),
    ) {
        let runs = vec![0; velocities.len()];
        let ds = synthetic(&velocities, &runs);
        let dir = tempfile::tempdir().expect("tempdir");
        let file = ds.save(&dir.path().join("p.kspd")).expect("saves");
        prop_assert_eq!(Dataset::load(&file).expect("loads"), ds);
    }
}

#[test]
fn a_lens_travels_in_version_3_and_a_pinhole_stays_version_2() {
    let lens = kspace_types::LensDistortion {
        k1: -0.1,
        k2: 0.02,
        p1: 0.001,
        p2: 0.0,
        k3: 0.0,
    };
    let mut sim = kspace_sim::panda::SimCollect::small();
    sim.collect.n_frames = 200;
    let pinhole = sim.run(|_, _| {}).expect("collects").0;
    // A camera that is not square to the arm's plane (20 degrees off to
    // the side, 0.3 m above), with the lens.
    let side = 20f64.to_radians();
    sim.sim.camera = kspace_types::CameraModel::look_at(
        kspace_types::Intrinsics::realsense_d435i_640x480(),
        nalgebra::Point3::new(0.25 + 1.75 * side.sin(), -1.75 * side.cos(), 0.77),
        nalgebra::Point3::new(0.25, 0.0, 0.47),
        nalgebra::Vector3::z(),
    )
    .expect("a camera")
    .with_distortion(lens)
    .expect("a lens");
    let distorted = sim.run(|_, _| {}).expect("collects").0;
    assert!(
        distorted.node_frames().len() > 5,
        "{}",
        distorted.node_frames().len()
    );
    assert_eq!(
        distorted.meta().camera.as_ref().map(|c| *c.distortion()),
        Some(lens)
    );
    // The lens moves the keypoints.
    assert_ne!(
        distorted.frames()[0].keypoints,
        pinhole.frames()[0].keypoints
    );
    let dir = tempfile::tempdir().expect("tempdir");
    let version = |path: &Path| {
        let bytes = std::fs::read(path).expect("read");
        u32::from_le_bytes(bytes[8..12].try_into().expect("a header"))
    };
    let file = pinhole
        .save(&dir.path().join("pinhole.kspd"))
        .expect("saves");
    assert_eq!(version(&file), 2);
    let file = distorted
        .save(&dir.path().join("lens.kspd"))
        .expect("saves");
    assert_eq!(version(&file), 3);
    let back = Dataset::load(&file).expect("loads");
    assert_eq!(back, distorted);
    assert_eq!(back.checksum(), distorted.checksum());
    assert_ne!(back.checksum(), pinhole.checksum());
    // And through JSON.
    let path = dir.path().join("lens.json");
    json::export(&distorted, &path).expect("exports");
    let value: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&path).expect("read")).expect("json");
    assert_eq!(value["camera"]["distortion"]["k1"], -0.1);
    assert_eq!(
        json::import(&path).expect("imports").meta().camera,
        distorted.meta().camera
    );
}
