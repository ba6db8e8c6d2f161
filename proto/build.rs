//! Compiles `kinevo/v1/*.proto` with protox (pure Rust, no system `protoc`) and writes the file
//! descriptor set next to the generated code so server reflection can embed it.

use std::{env, fs, path::PathBuf};

use prost::Message;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let protos = ["kinevo/v1/work_queue.proto", "kinevo/v1/monitor.proto"];
    for proto in protos {
        println!("cargo:rerun-if-changed={proto}");
    }
    let fds = protox::compile(protos, ["."])?;
    let out = PathBuf::from(env::var("OUT_DIR")?);
    // tonic-prost-build ignores `file_descriptor_set_path` on the `compile_fds` path: write it here.
    fs::write(out.join("kinevo_descriptor.bin"), fds.encode_to_vec())?;
    tonic_prost_build::configure()
        .build_client(true)
        .build_server(true)
        .compile_fds(fds)?;
    Ok(())
}
