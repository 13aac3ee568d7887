//! Where the extension finds libtorch at import: first the one inside the
//! `torch` wheel installed beside it (`site-packages/torch/lib`, so that
//! `pip install torch kspace` is the whole set-up), then the libtorch it
//! was built against (`$LIBTORCH/lib`, which `cargo xtask setup` makes from
//! that same wheel).

fn main() {
    println!("cargo:rustc-link-arg=-Wl,-rpath,$ORIGIN/../torch/lib");
    kspace_build::rpath_to_libtorch();
}
