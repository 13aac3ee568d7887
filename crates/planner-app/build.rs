//! Gives this crate's binary, tests and benches an rpath to libtorch (torch-sys's own
//! rpath does not reach final binaries) and, with feature `realsense`, to
//! librealsense2 (pkg-config's libdir), so they run without LD_LIBRARY_PATH.

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    println!("cargo:rerun-if-env-changed=PKG_CONFIG_PATH");
    if let Some(dir) = std::env::var_os("LIBTORCH") {
        println!(
            "cargo:rustc-link-arg=-Wl,-rpath,{}/lib",
            dir.to_string_lossy()
        );
    }
    if std::env::var_os("CARGO_FEATURE_REALSENSE").is_some()
        && let Some(dir) = realsense_libdir()
    {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}

fn realsense_libdir() -> Option<String> {
    let out = std::process::Command::new("pkg-config")
        .args(["--variable=libdir", "realsense2"])
        .output()
        .ok()?;
    let dir = String::from_utf8(out.stdout).ok()?.trim().to_owned();
    (out.status.success() && !dir.is_empty()).then_some(dir)
}
