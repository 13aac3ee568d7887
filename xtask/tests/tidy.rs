//! Tidy checks: the crate graph's rules, file headers, the architecture doc.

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

/// Direct `[dependencies]` (not dev) of a crate, by name; optional ones
/// (behind a feature) only when `optional` is set.
fn dependencies_with(krate: &str, optional: bool) -> BTreeSet<String> {
    let text = std::fs::read_to_string(root().join("crates").join(krate).join("Cargo.toml"))
        .expect("manifest");
    let mut in_deps = false;
    let mut deps = BTreeSet::new();
    for line in text.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if line.contains("optional = true") && !optional {
            continue;
        }
        if in_deps && let Some(name) = line.split(['.', ' ', '=']).next().filter(|n| !n.is_empty())
        {
            deps.insert(name.to_owned());
        }
    }
    deps
}

/// Direct non-optional `[dependencies]` of a crate, by name.
fn dependencies(krate: &str) -> BTreeSet<String> {
    dependencies_with(krate, false)
}

fn transitive(
    krate: &str,
    internal: &BTreeSet<String>,
    memo: &mut BTreeMap<String, BTreeSet<String>>,
) -> BTreeSet<String> {
    if let Some(d) = memo.get(krate) {
        return d.clone();
    }
    let mut all = dependencies(krate);
    for d in all.clone() {
        if internal.contains(&d) {
            all.extend(transitive(&d, internal, memo));
        }
    }
    memo.insert(krate.to_owned(), all.clone());
    all
}

#[test]
fn native_dependencies_stay_in_their_leaf_crates() {
    let internal: BTreeSet<String> = crates().into_iter().collect();
    let mut memo = BTreeMap::new();
    let torch_free = [
        "kspace-types",
        "hal-panda",
        "sampler-dataset",
        "metric-image",
        "collision-polygon",
        "lazy-prm",
        "servo-adaptive",
    ];
    for krate in torch_free {
        let deps = transitive(krate, &internal, &mut memo);
        for native in ["tch", "opencv", "metric-learned", "planner-app"] {
            assert!(!deps.contains(native), "{krate} depends on {native}");
        }
    }
    // hal-panda's camera backends sit behind features: its default build
    // stays free of native libraries for projects that reuse it.
    let optional = dependencies_with("hal-panda", true);
    for native in ["opencv", "realsense-rust", "franka"] {
        assert!(
            optional.contains(native) && !dependencies("hal-panda").contains(native),
            "hal-panda must keep {native} behind a feature"
        );
    }
    // The study's tests and other projects call it without OpenCV.
    for krate in ["metric-learned", "kspace-study"] {
        let deps = transitive(krate, &internal, &mut memo);
        assert!(!deps.contains("opencv"), "{krate} depends on opencv");
    }
    let xtask = std::fs::read_to_string(root().join("xtask/Cargo.toml")).expect("manifest");
    assert!(
        !xtask.contains("tch") && !xtask.contains("opencv"),
        "xtask must stay light"
    );
}

/// The layers of docs/architecture.md, bottom to top.
const ALGORITHM_CRATES: [&str; 6] = [
    "sampler-dataset",
    "metric-image",
    "metric-learned",
    "collision-polygon",
    "lazy-prm",
    "servo-adaptive",
];

#[test]
fn the_crate_graph_points_one_way() {
    let internal: BTreeSet<String> = crates().into_iter().collect();
    // Algorithm crates build on kspace-types and each other, never on the
    // hardware layer or the app.
    for krate in ALGORITHM_CRATES {
        for dep in dependencies(krate).intersection(&internal) {
            assert!(
                dep == "kspace-types" || ALGORITHM_CRATES.contains(&dep.as_str()),
                "{krate} depends on {dep}: algorithm crates may use only kspace-types and each other"
            );
        }
    }
    // The hardware layer sits below the study, the study below the page
    // and the app.
    for above in ["kspace-study", "kspace-ui", "planner-app"] {
        assert!(
            !dependencies("hal-panda").contains(above),
            "hal-panda depends on {above}"
        );
    }
    for above in ["kspace-ui", "planner-app"] {
        assert!(
            !dependencies("kspace-study").contains(above),
            "kspace-study depends on {above}"
        );
    }
    assert!(
        !dependencies("kspace-ui").contains("planner-app"),
        "kspace-ui depends on planner-app"
    );
    // Every crate is in a layer the doc names.
    for krate in &internal {
        assert!(
            [
                "kspace-types",
                "hal-panda",
                "kspace-study",
                "kspace-ui",
                "planner-app"
            ]
            .contains(&krate.as_str())
                || ALGORITHM_CRATES.contains(&krate.as_str()),
            "{krate} is in no layer of the architecture doc; add it to ALGORITHM_CRATES or the doc"
        );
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
fn kspace_types_is_at_the_bottom() {
    let deps = dependencies("kspace-types");
    let internal: BTreeSet<String> = crates().into_iter().collect();
    assert!(
        deps.is_disjoint(&internal),
        "kspace-types depends on {:?}",
        deps.intersection(&internal).collect::<Vec<_>>()
    );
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
