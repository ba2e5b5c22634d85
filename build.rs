//! Compiles `proto/` without a system protoc: protox parses the .proto files into a descriptor
//! set, tonic-prost-build generates the messages and the client from it (the server is
//! `src/grpc`, its methods made from the registry), and the encoded
//! set is written to OUT_DIR for gRPC server reflection.
use prost::Message;
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    println!("cargo:rerun-if-changed=proto");
    let fds = protox::compile(["magtensor/v1/magtensor.proto"], ["proto"])?;
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(out.join("magtensor_descriptor.bin"), fds.encode_to_vec())?;
    tonic_prost_build::configure()
        .build_server(false)
        .build_client(true)
        // prost's codec with decode errors as INVALID_ARGUMENT and answers encoded into a
        // buffer of their full length (src/wire/codec.rs).
        .codec_path("crate::wire::codec::ProtoCodec")
        // The job's own column types, with hand-written Messages for a fast packed-double
        // decode and encode (src/wire/packed.rs).
        .extern_path(
            ".magtensor.v1.SampleColumns",
            "crate::jobs::columns::SampleColumns",
        )
        .extern_path(
            ".magtensor.v1.EstimateColumns",
            "crate::jobs::columns::EstimateColumns",
        )
        .compile_fds(fds)?;
    Ok(())
}
