//! Links the trainer so that it finds libtorch where `scripts/setup.sh` put it (an rpath to
//! the `torch` wheel's `lib/`), and links libtorch's CUDA part even though no symbol of it is
//! named: it registers the CUDA backend when loaded, and `--as-needed` would drop it.

fn main() {
    println!("cargo:rerun-if-env-changed=LIBTORCH");
    let Ok(root) = std::env::var("LIBTORCH") else {
        return;
    };
    let lib = std::path::Path::new(&root).join("lib");
    println!("cargo:rustc-link-arg=-Wl,-rpath,{}", lib.display());
    if lib.join("libtorch_cuda.so").exists() {
        println!("cargo:rustc-link-arg=-Wl,--no-as-needed,-ltorch_cuda,--as-needed");
    }
}
