//! The fuzz targets' bodies: each feeds arbitrary bytes to one loader
//! through its public entry point and checks what a successful load
//! promises (it can be summarised, queried, written and read back the
//! same). A panic, an abort, a hang or an allocation over the limit that
//! `cargo xtask fuzz` sets is a finding; an `Err` is the right answer to
//! bad input.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use collision_polygon::{CheckMode, PolygonChecker, Scene};
use kspace_types::{ImageState, Sample};
use lazy_prm::{Endpoint, PathFile, Roadmap};
use sampler_dataset::{Dataset, DatasetSummary};

/// A folder for the files the loaders read, made once per process.
fn scratch() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let base = Path::new("/dev/shm");
        let dir = if base.is_dir() {
            tempfile::tempdir_in(base)
        } else {
            tempfile::tempdir()
        };
        dir.expect("a scratch folder")
    })
    .path()
}

/// Writes `data` to `name` in the scratch folder and returns its path.
fn file(name: &str, data: &[u8]) -> PathBuf {
    let path = scratch().join(name);
    std::fs::write(&path, data).expect("scratch write");
    path
}

/// The file a binary-format target loads. Checksums stop almost every
/// mutation at the header, so an input whose first byte is even is a
/// payload wrapped in a valid header of `magic` and `versions[first / 2 %
/// len]` (reaching bincode and validation); an odd first byte keeps the
/// rest as the whole file (reaching the header checks).
fn container_file(data: &[u8], magic: &[u8; 8], versions: &[u32]) -> Vec<u8> {
    match data.split_first() {
        Some((&first, rest)) if first % 2 == 0 => {
            let version = versions[usize::from(first / 2) % versions.len()];
            kspace_types::container::encode(magic, version, rest)
        }
        Some((_, rest)) => rest.to_vec(),
        None => Vec::new(),
    }
}

/// A dataset binary (`dataset.kspd`); see [`container_file`].
pub fn dataset(data: &[u8]) {
    let path = file("d.kspd", &container_file(data, b"KSPDSET\0", &[2]));
    if let Ok(ds) = Dataset::load(&path) {
        check_dataset(&ds);
    }
}

/// A dataset JSON export (`dataset import --json`).
pub fn dataset_json(data: &[u8]) {
    let path = file("d.json", data);
    if let Ok(ds) = sampler_dataset::json::import(&path) {
        check_dataset(&ds);
    }
}

/// What a loaded dataset promises: a summary, and a binary round trip.
fn check_dataset(ds: &Dataset) {
    let summary = DatasetSummary::of(ds);
    assert_eq!(summary.n_frames, ds.frames().len());
    let _ = summary.to_string();
    let out = scratch().join("round-trip.kspd");
    ds.save(&out).expect("a loaded dataset saves");
    let back = Dataset::load(&out).expect("and loads again");
    assert_eq!(back.frames(), ds.frames());
    assert_eq!(back.node_frames(), ds.node_frames());
}

/// A roadmap binary (`.kspr`), version 2 or 1; see [`container_file`].
pub fn roadmap(data: &[u8]) {
    let path = file("r.kspr", &container_file(data, b"KSPRMAP\0", &[2, 1]));
    let Ok(rm) = Roadmap::<Sample>::load(&path) else {
        return;
    };
    let _ = rm.info();
    let n = rm.n_nodes();
    if n >= 2 {
        let scene = Scene::empty([640, 480]);
        let checker = PolygonChecker::new(&scene, CheckMode::Swept).expect("empty scene");
        let metric = metric_image::ImageMetric;
        let _ = rm.query(
            &Endpoint::Node(0),
            &Endpoint::Node(n - 1),
            &metric,
            &checker,
            &mut rm.edge_cache(),
        );
    }
    let json = scratch().join("r.json");
    rm.export_json(&json).expect("a loaded roadmap exports");
}

/// A scene (`--scene`): parsed, validated, and every obstacle checked
/// against a state.
pub fn scene(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(scene) = Scene::from_json(text) else {
        return;
    };
    for mode in [CheckMode::Swept, CheckMode::Segments] {
        let checker = PolygonChecker::new(&scene, mode).expect("a valid scene makes a checker");
        let a = ImageState::new(&[[10.0, 10.0], [300.0, 200.0], [600.0, 400.0]]).expect("state");
        let b = ImageState::new(&[[10.0, 10.0], [200.0, 300.0], [100.0, 450.0]]).expect("state");
        use kspace_types::EdgeChecker;
        let _ = checker.state_free(&a);
        let _ = checker.edge_free(&a, &b);
    }
}

/// A path file (`run --path`): a valid one writes and reads back equal.
pub fn path(data: &[u8]) {
    let Ok(p) = PathFile::from_json(data, Path::new("p.json")) else {
        return;
    };
    let out = scratch().join("p.json");
    p.write(&out).expect("a valid path writes");
    let back = PathFile::read(&out).expect("and reads again");
    assert_eq!(back.states(), p.states());
}

/// A model card (`MODEL.card.json`).
pub fn model_card(data: &[u8]) {
    let path = file("m.card.json", data);
    if let Ok(card) = metric_learned::ModelCard::read(&path) {
        assert_eq!(card.input_width, 4 * card.n_keypoints);
    }
}

/// A KPDataGenerator folder: the input is split at `\n#--\n` into a
/// keypoint file, its `_vel` and its `_joint_angles` side files; the
/// keypoint file is written twice (two ids), so pairs form.
pub fn kpdg(data: &[u8]) {
    let dir = scratch().join("kpdg");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("scratch folder");
    let mut parts = split(data, b"\n#--\n");
    let keypoints = parts.next().unwrap_or_default();
    std::fs::write(dir.join("000000.json"), keypoints).expect("write");
    std::fs::write(dir.join("000001.json"), keypoints).expect("write");
    for suffix in ["_vel", "_joint_angles"] {
        if let Some(side) = parts.next() {
            std::fs::write(dir.join(format!("000000{suffix}.json")), side).expect("write");
        }
    }
    if let Ok((ds, _)) = sampler_dataset::kpdg::import(&dir, 1.0 / 15.0, &[1, 3, 5]) {
        check_dataset(&ds);
    }
    let _ = sampler_dataset::kpdg::read_labelled_images(&dir);
}

/// An image-state file (`--start FILE`, `--goal FILE`).
pub fn image_state(data: &[u8]) {
    if let Ok(state) = ImageState::from_json(data) {
        let text = serde_json::to_vec(&state).expect("serialises");
        assert_eq!(ImageState::from_json(&text).expect("reads back"), state);
    }
}

fn split<'a>(data: &'a [u8], sep: &'a [u8]) -> impl Iterator<Item = &'a [u8]> {
    let mut rest = Some(data);
    std::iter::from_fn(move || {
        let r = rest?;
        match r.windows(sep.len()).position(|w| w == sep) {
            Some(i) => {
                rest = Some(&r[i + sep.len()..]);
                Some(&r[..i])
            }
            None => {
                rest = None;
                Some(r)
            }
        }
    })
}
