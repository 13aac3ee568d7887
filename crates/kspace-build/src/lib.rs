//! What the workspace's build scripts share: rpaths to the native
//! libraries its crates load, so that their binaries, tests, benches and
//! examples run without `LD_LIBRARY_PATH`. torch-sys's and
//! realsense-sys's own link lines do not reach final binaries.
//!
//! A crate's `build.rs` that links tch and, behind its feature
//! `realsense`, librealsense:
//!
//! ```no_run
//! kspace_build::rpath_to_libtorch();
//! kspace_build::rpath_to_librealsense_with_feature();
//! ```

use std::process::Command;

/// Adds `$LIBTORCH/lib` to the rpath of this crate's final binaries, when
/// `LIBTORCH` is set (as `cargo xtask setup` sets it in
/// `.cargo/config.toml`).
pub fn rpath_to_libtorch() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Some(dir) = std::env::var_os("LIBTORCH") {
        println!(
            "cargo:rustc-link-arg=-Wl,-rpath,{}/lib",
            dir.to_string_lossy()
        );
    }
}

/// With the building crate's feature `realsense` on, adds librealsense2's
/// directory (pkg-config's `libdir`) to the rpath of its final binaries.
pub fn rpath_to_librealsense_with_feature() {
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    if std::env::var_os("CARGO_FEATURE_REALSENSE").is_none() {
        return;
    }
    if let Some(dir) = pkg_config_libdir("realsense2") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}

/// With the building crate's feature `softarm` on, adds libmujoco's
/// directory (`MUJOCO_DYNAMIC_LINK_DIR`, which `.cargo/config.toml` points
/// at `cargo xtask setup`'s unpacked wheel) to the rpath of its final
/// binaries.
pub fn rpath_to_mujoco_with_feature() {
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if std::env::var_os("CARGO_FEATURE_SOFTARM").is_none() {
        return;
    }
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}

/// pkg-config's `libdir` of `package`, if pkg-config knows it.
fn pkg_config_libdir(package: &str) -> Option<String> {
    let out = Command::new("pkg-config")
        .args(["--variable=libdir", package])
        .output()
        .ok()?;
    let dir = String::from_utf8(out.stdout).ok()?.trim().to_owned();
    (out.status.success() && !dir.is_empty()).then_some(dir)
}
