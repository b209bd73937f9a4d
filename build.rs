//! Gives every binary and test of this crate an rpath to the project-local LibTorch (set by
//! scripts/env.sh), so they run without LD_LIBRARY_PATH.
fn main() {
    println!("cargo:rerun-if-env-changed=SSSMNET_TORCH_LIB");
    if let Ok(dir) = std::env::var("SSSMNET_TORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
    }
}
