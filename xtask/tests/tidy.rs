//! Tidy checks: the crate graph as cargo resolves it (`cargo metadata` for
//! every kind of dependency, `cargo tree` for what each crate's own build
//! pulls in), file headers, the architecture doc.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("xtask sits below the root")
        .to_owned()
}

fn crates() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(root().join("crates"))
        .expect("crates/ exists")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// `cargo metadata` of the workspace, once.
fn metadata() -> &'static serde_json::Value {
    static META: std::sync::OnceLock<serde_json::Value> = std::sync::OnceLock::new();
    META.get_or_init(|| {
        let out = std::process::Command::new(env!("CARGO"))
            .args(["metadata", "--format-version", "1", "--locked"])
            .current_dir(root())
            .output()
            .expect("cargo metadata runs");
        assert!(
            out.status.success(),
            "cargo metadata failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("cargo metadata's JSON")
    })
}

/// How one workspace crate depends on another.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Kind {
    Normal,
    Dev,
    Build,
}

/// Every dependency of each workspace crate on another, from its manifest
/// as cargo reads it: `(from, to, kind, optional)`.
fn internal_edges() -> Vec<(String, String, Kind, bool)> {
    let members: BTreeSet<String> = crates().into_iter().chain(["xtask".to_owned()]).collect();
    let mut edges = Vec::new();
    for pkg in metadata()["packages"].as_array().expect("packages") {
        let name = pkg["name"].as_str().expect("a name");
        if !members.contains(name) || pkg["source"].is_string() {
            continue;
        }
        for dep in pkg["dependencies"].as_array().expect("dependencies") {
            let to = dep["name"].as_str().expect("a name");
            if !members.contains(to) {
                continue;
            }
            let kind = match dep["kind"].as_str() {
                Some("dev") => Kind::Dev,
                Some("build") => Kind::Build,
                _ => Kind::Normal,
            };
            let optional = dep["optional"].as_bool().unwrap_or(false);
            edges.push((name.to_owned(), to.to_owned(), kind, optional));
        }
    }
    edges.sort();
    edges.dedup();
    edges
}

/// A crate's manifest dependency on `dep` (any kind), when it has one.
fn manifest_dependency(krate: &str, dep: &str) -> Option<serde_json::Value> {
    metadata()["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .find(|p| p["name"] == krate && !p["source"].is_string())?["dependencies"]
        .as_array()?
        .iter()
        .find(|d| d["name"] == dep && d["kind"].is_null())
        .cloned()
}

/// The packages a crate's own build pulls in (normal dependencies, its
/// default features, or `features`), as `cargo tree` resolves them.
fn build_tree(krate: &str, features: &[&str]) -> BTreeSet<String> {
    let mut cmd = std::process::Command::new(env!("CARGO"));
    cmd.args([
        "tree", "--locked", "-e", "normal", "--prefix", "none", "--format", "{p}", "-p", krate,
    ])
    .current_dir(root());
    if !features.is_empty() {
        cmd.args(["--features", &features.join(",")]);
    }
    let out = cmd.output().expect("cargo tree runs");
    assert!(
        out.status.success(),
        "cargo tree -p {krate} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(str::to_owned)
        .collect()
}

/// The layers of docs/architecture.md, bottom to top: a crate's normal
/// dependencies lie in lower layers (the algorithm crates may also use
/// each other).
const LAYERS: [(&[&str], &str); 8] = [
    (&["kspace-build"], "the build scripts' helper"),
    (&["kspace-types"], "the vocabulary"),
    (&ALGORITHM_CRATES, "the algorithms"),
    (&["hal-panda", "kspace-vision"], "the hardware and the eyes"),
    (&["kspace-sim"], "the simulators"),
    (&["kspace-study"], "the study"),
    (&["kspace-ui"], "the page"),
    (&["planner-app", "kspace-py"], "the front ends"),
];

fn layer_of(krate: &str) -> Option<usize> {
    LAYERS
        .iter()
        .position(|(members, _)| members.contains(&krate))
}

/// The algorithm crates of docs/architecture.md.
const ALGORITHM_CRATES: [&str; 6] = [
    "sampler-dataset",
    "metric-image",
    "metric-learned",
    "collision-polygon",
    "lazy-prm",
    "servo-adaptive",
];

#[test]
fn every_crate_is_in_a_layer_of_the_architecture_doc() {
    for krate in crates() {
        assert!(
            layer_of(&krate).is_some(),
            "{krate} is in no layer of the architecture doc; add it to tidy.rs's LAYERS and the doc"
        );
    }
}

#[test]
fn the_crate_graph_points_one_way() {
    for (from, to, kind, _) in internal_edges() {
        if kind != Kind::Normal || from == "xtask" {
            continue;
        }
        let (a, b) = (layer_of(&from), layer_of(&to));
        let algorithms = layer_of(ALGORITHM_CRATES[0]);
        let same_algorithms = a == algorithms && b == algorithms;
        assert!(
            same_algorithms || (a.is_some() && b.is_some() && b < a),
            "{from} ({}) depends on {to} ({}): a crate uses only the layers below it",
            a.map_or("no layer", |i| LAYERS[i].1),
            b.map_or("no layer", |i| LAYERS[i].1),
        );
    }
}

/// Regression: sampler-dataset's tests used the simulator, which depends
/// on sampler-dataset: a cycle through a dev-dependency. No crate reaches
/// itself through any kind of dependency.
#[test]
fn no_crate_depends_on_itself_through_its_tests() {
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, to, _, _) in internal_edges() {
        out.entry(from).or_default().insert(to);
    }
    fn reaches(
        out: &BTreeMap<String, BTreeSet<String>>,
        at: &str,
        goal: &str,
        path: &mut Vec<String>,
        seen: &mut BTreeSet<String>,
    ) -> bool {
        for next in out.get(at).into_iter().flatten() {
            path.push(next.clone());
            if next == goal || (seen.insert(next.clone()) && reaches(out, next, goal, path, seen)) {
                return true;
            }
            path.pop();
        }
        false
    }
    for krate in out.keys() {
        let mut path = vec![krate.clone()];
        let found = reaches(&out, krate, krate, &mut path, &mut BTreeSet::new());
        assert!(!found, "a dependency cycle: {}", path.join(" -> "));
    }
}

#[test]
fn native_dependencies_stay_in_their_leaf_crates() {
    // libtorch: the learned metric, the detector, and what uses them.
    let torch = [
        "metric-learned",
        "kspace-vision",
        "kspace-study",
        "kspace-ui",
        "planner-app",
        "kspace-py",
    ];
    // OpenCV: the command line (recordings, drawings), hal-panda behind
    // feature `recorded`, and the colour-marker detector (kspace-vision's
    // feature `markers`, on by default) with what uses kspace-vision.
    let opencv = [
        "kspace-vision",
        "kspace-study",
        "kspace-ui",
        "planner-app",
        "kspace-py",
    ];
    // MuJoCo: the soft arm, kspace-sim's feature `softarm`, on by default
    // in the command line and the Python package alone.
    let mujoco = ["planner-app", "kspace-py"];
    for krate in crates() {
        let tree = build_tree(&krate, &[]);
        assert_eq!(
            tree.contains("tch"),
            torch.contains(&krate.as_str()),
            "{krate}'s build {} libtorch (tch)",
            if tree.contains("tch") { "has" } else { "lacks" }
        );
        assert_eq!(
            tree.contains("opencv"),
            opencv.contains(&krate.as_str()),
            "{krate}'s build {} OpenCV",
            if tree.contains("opencv") {
                "has"
            } else {
                "lacks"
            }
        );
        assert_eq!(
            tree.contains("mujoco-rs"),
            mujoco.contains(&krate.as_str()),
            "{krate}'s default build {} MuJoCo (the soft arm sits behind kspace-sim's feature softarm, which the command line and the Python package turn on)",
            if tree.contains("mujoco-rs") {
                "has"
            } else {
                "lacks"
            }
        );
        for hardware in ["franka-rs", "realsense-rust"] {
            assert!(
                !tree.contains(hardware),
                "{krate}'s default build has {hardware}: real hardware sits behind features"
            );
        }
    }
    // The backends are there when asked for, in hal-panda alone.
    for (feature, native) in [
        ("franka", "franka-rs"),
        ("realsense", "realsense-rust"),
        ("recorded", "opencv"),
    ] {
        assert!(
            build_tree("hal-panda", &[feature]).contains(native),
            "hal-panda's feature {feature} does not bring {native}"
        );
        let dep = manifest_dependency("hal-panda", native)
            .unwrap_or_else(|| panic!("hal-panda names {native}"));
        assert_eq!(
            dep["optional"], true,
            "hal-panda's {native} must be optional"
        );
    }
    // MuJoCo: the soft arm, in kspace-sim alone, behind its feature.
    assert!(
        build_tree("kspace-sim", &["softarm"]).contains("mujoco-rs"),
        "kspace-sim's feature softarm does not bring mujoco-rs"
    );
    let dep = manifest_dependency("kspace-sim", "mujoco-rs").expect("kspace-sim names mujoco-rs");
    assert_eq!(
        dep["optional"], true,
        "kspace-sim's mujoco-rs must be optional"
    );
    let xtask = build_tree("xtask", &[]);
    assert!(
        !xtask.contains("tch") && !xtask.contains("opencv"),
        "xtask must stay light"
    );
}

#[test]
fn the_algorithm_crates_name_no_particular_arm() {
    // The algorithms take any arm: no Panda, Franka or soft arm by name
    // (the simulators and hal-panda hold those).
    let names = ["panda", "franka", "softarm", "soft arm", "continuum"];
    for krate in ALGORITHM_CRATES.iter().chain(&["kspace-types"]) {
        let mut files = Vec::new();
        rust_files(&root().join("crates").join(krate).join("src"), &mut files);
        for f in files {
            let text = std::fs::read_to_string(&f).expect("read").to_lowercase();
            for name in names {
                let named = text.match_indices(name).any(|(i, _)| {
                    let after = text[i + name.len()..].chars().next();
                    let before = text[..i].chars().next_back();
                    !after.is_some_and(char::is_alphanumeric)
                        && !before.is_some_and(char::is_alphanumeric)
                });
                assert!(
                    !named,
                    "{} names {name:?}: the algorithm crates take any arm",
                    f.display()
                );
            }
        }
    }
}

#[test]
fn nothing_that_plans_or_servos_reads_joint_angles() {
    // The joint read-out exists for data collection alone.
    for krate in [
        "metric-image",
        "metric-learned",
        "collision-polygon",
        "lazy-prm",
        "servo-adaptive",
        "kspace-vision",
    ] {
        let mut files = Vec::new();
        rust_files(&root().join("crates").join(krate).join("src"), &mut files);
        for f in files {
            let text = std::fs::read_to_string(&f).expect("read");
            for name in ["JointReadout", "read_joints_rad", "ground_truth"] {
                assert!(
                    !text.contains(name),
                    "{} mentions {name}: nothing that plans or servos may read joint angles",
                    f.display()
                );
            }
        }
    }
}

#[test]
fn every_crate_has_its_section_in_the_architecture_doc() {
    let doc =
        std::fs::read_to_string(root().join("docs/architecture.md")).expect("docs/architecture.md");
    for krate in crates().into_iter().chain(["xtask".to_owned()]) {
        assert!(
            doc.contains(&format!("### `{krate}`")),
            "docs/architecture.md has no section for {krate}"
        );
    }
    assert!(doc.contains("**Invariant:**"));
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).expect("dir") {
        let p = e.expect("entry").path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

#[test]
fn every_rust_file_says_what_it_is_for() {
    let mut files = Vec::new();
    rust_files(&root().join("crates"), &mut files);
    rust_files(&root().join("xtask"), &mut files);
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read");
        assert!(
            text.starts_with("//!"),
            "{} does not open with a //! line",
            f.display()
        );
    }
}

#[test]
fn every_member_uses_the_workspace_lints() {
    for krate in crates() {
        let text = std::fs::read_to_string(root().join("crates").join(&krate).join("Cargo.toml"))
            .expect("manifest");
        assert!(
            text.contains("[lints]\nworkspace = true"),
            "{krate} does not use the workspace lints"
        );
    }
}

/// The crates that are libraries for others to call: every member but
/// the binary, the build scripts' helper (a build script fails by
/// panicking with its message) and the Python extension (its errors are
/// Python exceptions).
const NOT_LIBRARIES: [&str; 3] = ["planner-app", "kspace-build", "kspace-py"];

#[test]
fn every_library_crate_returns_its_own_typed_errors() {
    let members: BTreeSet<String> = crates().into_iter().collect();
    let mut checked = 0;
    for pkg in metadata()["packages"].as_array().expect("packages") {
        let name = pkg["name"].as_str().expect("a name");
        if !members.contains(name) || pkg["source"].is_string() || NOT_LIBRARIES.contains(&name) {
            continue;
        }
        let normal: BTreeSet<&str> = pkg["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter(|d| d["kind"].is_null())
            .filter_map(|d| d["name"].as_str())
            .collect();
        assert!(
            !normal.contains("anyhow"),
            "{name} is a library and depends on anyhow: give it a thiserror enum (anyhow belongs to the binary, xtask, tests and examples)"
        );
        assert!(
            normal.contains("thiserror"),
            "{name} is a library without thiserror: its errors should be a typed enum"
        );
        checked += 1;
    }
    assert!(checked >= 10, "only {checked} library crates found");
}

/// The value of `const NAME: &str = "...";` in `text`.
fn str_const(text: &str, name: &str) -> Option<String> {
    let line = text
        .lines()
        .find(|l| l.starts_with(&format!("const {name}: &str = ")))?;
    Some(line.split('"').nth(1)?.to_owned())
}

#[test]
fn the_python_package_pins_the_libtorch_and_libmujoco_it_is_built_against() {
    let setup = std::fs::read_to_string(root().join("xtask/src/setup.rs")).expect("setup.rs");
    let pyproject = std::fs::read_to_string(root().join("crates/kspace-py/pyproject.toml"))
        .expect("crates/kspace-py/pyproject.toml");
    for (name, package) in [("TORCH_VERSION", "torch"), ("MUJOCO_VERSION", "mujoco")] {
        let version = str_const(&setup, name).unwrap_or_else(|| panic!("setup.rs has no {name}"));
        let pin = format!("\"{package}=={version}\"");
        assert!(
            pyproject.contains(&pin),
            "crates/kspace-py/pyproject.toml does not pin {pin}: the wheel loads the {package} it was built against (setup.rs {name} = {version})"
        );
    }
}
