//! Generates the Rust types and tonic stubs from `ker/v1/*.proto`, with a descriptor set for
//! gRPC reflection. protoc comes from the vendored crate, so nothing has to be installed.
use std::{env, path::PathBuf};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // SAFETY: build scripts are single-threaded; nothing else reads the environment now.
    unsafe { env::set_var("PROTOC", protoc_bin_vendored::protoc_bin_path()?) };
    let out = PathBuf::from(env::var("OUT_DIR")?);
    let protos = ["ker/v1/replay.proto", "ker/v1/policy.proto"];
    tonic_prost_build::configure()
        .file_descriptor_set_path(out.join("ker_descriptor.bin"))
        .type_attribute(".", "#[derive(serde::Serialize)]")
        .bytes(".")
        .compile_protos(&protos, &["."])?;
    for p in protos {
        println!("cargo:rerun-if-changed={p}");
    }
    Ok(())
}
