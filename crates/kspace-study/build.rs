//! Gives this crate's tests, benches and examples an rpath to libtorch
//! and, with feature `softarm`, to libmujoco, so they run without
//! LD_LIBRARY_PATH (crates/kspace-build).

fn main() {
    kspace_build::rpath_to_libtorch();
    kspace_build::rpath_to_mujoco_with_feature();
}
