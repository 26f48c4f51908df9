//! The KER/GER system's wire format, generated from `proto/ker/v1/*.proto` at build time.
//!
//! The `.proto` files are the one source of truth: the Python actors generate their stubs
//! from the same files (see `actor/`). Beside the generated code, only the float arrays'
//! codecs (`floats`); what the servers share at run time is `ker-runtime`.

/// Package `ker.v1`: messages, and the `ReplayService` and `PolicyService` clients and servers.
pub mod v1 {
    tonic::include_proto!("ker.v1");
}

/// Encoded `FileDescriptorSet` of every `.proto` file, for gRPC server reflection.
pub const FILE_DESCRIPTOR_SET: &[u8] = tonic::include_file_descriptor_set!("ker_descriptor");

pub mod floats;
