//! rpath to the project-local LibTorch (scripts/env.sh), and, for a CUDA torch, a forced link of
//! libtorch_cuda: tch links it, but `--as-needed` drops it because no symbol of it is referenced,
//! and then `Cuda::is_available()` is false on a GPU machine.
fn main() {
    println!("cargo:rerun-if-env-changed=SSSMNET_TORCH_LIB");
    println!("cargo:rerun-if-env-changed=SSSMNET_LINK_CUDA");
    if let Ok(dir) = std::env::var("SSSMNET_TORCH_LIB") {
        println!("cargo:rustc-link-arg=-Wl,-rpath,{dir}");
        if std::env::var("SSSMNET_LINK_CUDA").as_deref() == Ok("1") {
            println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-L{dir},-ltorch_cuda,--as-needed");
        }
    }
}
