//! With feature `realsense`, gives this crate's tests and examples an rpath
//! to librealsense2, so they run without LD_LIBRARY_PATH
//! (crates/kspace-build).

fn main() {
    kspace_build::rpath_to_librealsense_with_feature();
}
