//! Compiles `proto/formation.proto`, the schema of the project's own log messages, into a
//! protobuf `FileDescriptorSet` that the binary embeds and every log carries.

fn main() {
    println!("cargo:rerun-if-changed=proto/formation.proto");
    let descriptors = match protox::compile(["formation.proto"], ["proto"]) {
        Ok(d) => d,
        Err(e) => {
            // The build's own input: its error is the build's output.
            eprintln!("proto/formation.proto: {e:?}");
            std::process::exit(1);
        }
    };
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"))
        .join("formation_descriptors.bin");
    std::fs::write(&out, prost::Message::encode_to_vec(&descriptors))
        .unwrap_or_else(|e| panic!("{}: {e}", out.display()));
}
