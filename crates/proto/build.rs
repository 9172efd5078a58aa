//! Generates the uavirs.v1 messages and tonic stubs with the pure-Rust `protox` compiler, so
//! building needs no system `protoc`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../proto");
    let file = root.join("uavirs/v1/learner.proto");
    println!("cargo:rerun-if-changed={}", file.display());
    let fds = protox::compile([&file], [&root])?;
    tonic_prost_build::configure()
        // Payloads and weights as `bytes::Bytes`: zero-copy decode and cheap clones when the
        // same weights go to every worker.
        .bytes(".uavirs.v1")
        .compile_fds(fds)?;
    Ok(())
}
