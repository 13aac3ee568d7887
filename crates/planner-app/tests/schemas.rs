//! The JSON Schema of every public JSON format, generated from the types
//! that read and write it: `docs/schemas/*.schema.json` must be what the
//! types generate today (`KSPACE_UPDATE_SCHEMAS=1` rewrites them), and the
//! project's own files must validate against them while a misspelt field
//! must not.

use std::path::{Path, PathBuf};

use serde_json::Value;

mod support;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(path: &Path) -> Value {
    serde_json::from_slice(
        &std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())),
    )
    .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The roadmap seed of the fuzz corpus (a whole file after one selector
/// byte), exported as JSON.
fn roadmap_export() -> Value {
    let dir = tempfile::tempdir().expect("tempdir");
    let bytes = std::fs::read(root().join("fuzz/seeds/roadmap/whole-small.kspr")).expect("seed");
    let file = dir.path().join("r.kspr");
    std::fs::write(&file, &bytes[1..]).expect("write");
    let rm = lazy_prm::Roadmap::<kspace_types::Sample>::load(&file).expect("loads");
    let json = dir.path().join("r.json");
    rm.export_json(&json).expect("exports");
    read(&json)
}

/// The outcome of a short simulated run (`run --json`).
fn run_outcome() -> Value {
    let dir = tempfile::tempdir().expect("tempdir");
    let d = |p: &str| dir.path().join(p).display().to_string();
    support::small_image_roadmap(dir.path());
    let scene = root().join("fixtures/scenes/empty.json");
    support::app_ok(&[
        "run",
        "--roadmap",
        &d("image.kspr"),
        "--scene",
        &scene.display().to_string(),
        "--start",
        "3",
        "--goal",
        "291",
        "--json",
        &d("run.json"),
    ]);
    read(&dir.path().join("run.json"))
}

/// What `detector detect --json` writes for one rendered image.
fn detections() -> Value {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    support::app_ok(&[
        "detector",
        "data",
        "--out",
        &data.display().to_string(),
        "--frames",
        "1",
        "--occluders",
        "0",
    ]);
    let json = dir.path().join("found.json");
    support::app_ok(&[
        "detector",
        "detect",
        "--model",
        &root()
            .join("fixtures/detector/panda-sim.pt")
            .display()
            .to_string(),
        "--json",
        &json.display().to_string(),
        &data.join("images/000000.png").display().to_string(),
    ]);
    read(&json)
}

/// Each format: its schema, files that must validate, and where a field
/// is renamed to a misspelling that must not. `results` has no sample
/// here: the paper experiment's test in `cli.rs` validates its
/// `results.json` against the committed schema.
fn formats() -> Vec<(&'static str, schemars::Schema, Vec<Value>, &'static str)> {
    let scenes: Vec<Value> = std::fs::read_dir(root().join("fixtures/scenes"))
        .expect("scenes")
        .map(|e| read(&e.expect("entry").path()))
        .collect();
    let seed = |p: &str| read(&root().join("fuzz/seeds").join(p));
    let mut formats = vec![
        (
            "scene",
            schemars::schema_for!(collision_polygon::Scene),
            scenes,
            "safety_margin_px",
        ),
        (
            "path",
            schemars::schema_for!(lazy_prm::PathFile),
            vec![seed("path/small.json")],
            "waypoints",
        ),
        (
            "image-state",
            schemars::schema_for!(kspace_types::ImageState),
            vec![seed("image_state/bare.json")],
            "",
        ),
        (
            "model-card",
            schemars::schema_for!(metric_learned::ModelCard),
            vec![seed("model_card/card.json")],
            "n_joints",
        ),
        (
            "dataset",
            sampler_dataset::json::schema(),
            vec![seed("dataset_json/small.json")],
            "frames",
        ),
        (
            "roadmap",
            lazy_prm::roadmap_json_schema(),
            vec![roadmap_export()],
            "edges",
        ),
        (
            "run-outcome",
            kspace_study::schemas::run_outcome_schema(),
            vec![run_outcome()],
            "waypoints_reached",
        ),
        (
            "results",
            kspace_study::schemas::results_schema(),
            vec![],
            "",
        ),
        (
            "ablation",
            kspace_study::schemas::ablation_schema(),
            vec![],
            "",
        ),
        ("spread", kspace_study::schemas::spread_schema(), vec![], ""),
        (
            "detector-report",
            schemars::schema_for!(kspace_vision::DetectorReport),
            vec![read(
                &root().join("fixtures/detector/panda-sim.report.json"),
            )],
            "found_pct",
        ),
        (
            "detector-recipe",
            schemars::schema_for!(kspace_vision::Recipe),
            vec![read(
                &root().join("fixtures/detector/panda-sim.recipe.json"),
            )],
            "frames",
        ),
        (
            "keypoint-chain",
            schemars::schema_for!(kspace_vision::KeypointChain),
            vec![read(&root().join("fixtures/detector/panda-sim.chain.json"))],
            "lengths_px",
        ),
        (
            "detections",
            schemars::schema_for!(Vec<kspace_vision::DetectedImage>),
            vec![detections()],
            "keypoints",
        ),
    ];
    #[cfg(feature = "softarm")]
    formats.push((
        "softarm-study",
        kspace_study::schemas::softarm_study_schema(),
        vec![],
        "",
    ));
    formats
}

#[test]
fn schemas_are_current_and_validate_the_formats() {
    let update = std::env::var_os("KSPACE_UPDATE_SCHEMAS").is_some();
    for (name, schema, samples, field) in formats() {
        let path = root().join(format!("docs/schemas/{name}.schema.json"));
        let text = serde_json::to_string_pretty(&schema).expect("serialises") + "\n";
        if update {
            std::fs::create_dir_all(path.parent().expect("parent")).expect("mkdir");
            std::fs::write(&path, &text).expect("write");
        }
        let committed = std::fs::read_to_string(&path).unwrap_or_default();
        assert!(
            committed == text,
            "{} is not what the types generate; run KSPACE_UPDATE_SCHEMAS=1 cargo test -p planner-app --test schemas and commit it",
            path.display()
        );
        let validator = jsonschema::validator_for(schema.as_value()).expect("a valid schema");
        for sample in &samples {
            let errors: Vec<String> = validator
                .iter_errors(sample)
                .map(|e| e.to_string())
                .collect();
            assert!(errors.is_empty(), "{name}: {errors:?}");
        }
        if !field.is_empty() {
            let mut bad = samples[0].clone();
            // In an array of records, the first record's field.
            let object = match bad {
                Value::Array(ref mut a) => a[0].as_object_mut(),
                ref mut v => v.as_object_mut(),
            }
            .expect("an object");
            let v = object.remove(field).expect("the field");
            object.insert(format!("{field}_typo"), v);
            assert!(
                !validator.is_valid(&bad),
                "{name}: a misspelt {field} validated"
            );
        }
    }
    // An image state of one keypoint, or of a non-number, does not.
    let schema = schemars::schema_for!(kspace_types::ImageState);
    let validator = jsonschema::validator_for(schema.as_value()).expect("valid");
    assert!(!validator.is_valid(&serde_json::json!([[1.0, 2.0]])));
    assert!(!validator.is_valid(&serde_json::json!([[1.0, 2.0], ["x", 3.0]])));
}
