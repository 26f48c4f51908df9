//! What the KER/GER system's servers and clients share at run time, apart from the wire
//! format (`ker-proto`):
//! - [`access`]: who may call the servers (loopback, TLS, the shared token) and how clients
//!   prove it;
//! - [`metrics`]: the Prometheus endpoint (`--metrics-listen`);
//! - [`process`]: log set-up, the signals that start a graceful shutdown, interval flags;
//! - [`transport`]: what every gRPC server does with its listener and its connections
//!   (TCP_NODELAY; a close that does not reset a peer still sending).

pub mod access;
pub mod metrics;
pub mod process;
pub mod transport;
