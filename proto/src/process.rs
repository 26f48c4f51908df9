//! What every binary of the system does the same way at its edge: log set-up and the
//! signals that start a graceful shutdown.

use tracing_subscriber::EnvFilter;

/// Logs to stderr, at `RUST_LOG`'s filter, `info` when it is unset or invalid.
pub fn init_tracing() {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .init();
}

/// Resolves on the first SIGINT or SIGTERM. Call it inside a tokio runtime.
pub async fn shutdown_signal() -> std::io::Result<()> {
    use tokio::signal::unix::{SignalKind, signal};
    let mut term = signal(SignalKind::terminate())?;
    let mut int = signal(SignalKind::interrupt())?;
    tokio::select! {
        _ = int.recv() => {}
        _ = term.recv() => {}
    }
    Ok(())
}
