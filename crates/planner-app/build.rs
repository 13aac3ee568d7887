//! Gives this crate's binary, tests and benches an rpath to libtorch and,
//! with feature `realsense`, to librealsense2, and with `softarm` to
//! libmujoco, so they run without LD_LIBRARY_PATH (crates/kspace-build).

fn main() {
    kspace_build::rpath_to_libtorch();
    kspace_build::rpath_to_librealsense_with_feature();
    kspace_build::rpath_to_mujoco_with_feature();
}
