//! Where the extension finds libtorch at import: first the one inside the
//! `torch` wheel installed beside it (`site-packages/torch/lib`, so that
//! `pip install torch kspace` is the whole set-up), then the libtorch it
//! was built against (`$LIBTORCH/lib`, which `cargo xtask setup` makes from
//! that same wheel). libmujoco, for the soft arm, likewise: the `mujoco`
//! wheel's (`site-packages/mujoco`), then `$MUJOCO_DYNAMIC_LINK_DIR`'s.

fn main() {
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../torch/lib");
    kspace_build::rpath_to_libtorch();
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../mujoco");
    println!("cargo:rerun-if-env-changed=MUJOCO_DYNAMIC_LINK_DIR");
    if let Some(dir) = std::env::var_os("MUJOCO_DYNAMIC_LINK_DIR") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{}", dir.to_string_lossy());
    }
}
