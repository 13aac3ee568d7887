//! Gives this crate's tests, benches and examples an rpath to libtorch, so
//! they run without LD_LIBRARY_PATH (torch-sys's own rpath does not reach
//! final binaries).

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    if let Some(dir) = std::env::var_os("LIBTORCH") {
        println!(
            "cargo:rustc-link-arg=-Wl,-rpath,{}/lib",
            dir.to_string_lossy()
        );
    }
}
