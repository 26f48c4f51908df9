//! What every binary of the system does the same way at its edge: log set-up, the signals
//! that start a graceful shutdown, and interval flags.

use std::time::Duration;

use tokio_util::sync::CancellationToken;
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

/// Cancels `token` on the first SIGINT or SIGTERM (or at once, with an error logged, where
/// the signals cannot be watched), logging `stopping` first. Call it inside a tokio runtime.
pub fn cancel_on_signal(token: CancellationToken, stopping: &'static str) {
    tokio::spawn(async move {
        if let Err(e) = shutdown_signal().await {
            tracing::error!(error = %e, "cannot watch for SIGINT/SIGTERM; stopping");
        }
        tracing::info!("{stopping}");
        token.cancel();
    });
}

/// The longest interval a flag may ask for: ten years, beyond any run and far inside what
/// the clocks' arithmetic holds (`Instant + Duration` panics on overflow).
pub const MAX_INTERVAL_S: f64 = 10.0 * 365.25 * 86_400.0;

#[derive(Debug, thiserror::Error, PartialEq)]
#[error(
    "{flag} must be a positive number of seconds up to {MAX_INTERVAL_S} (ten years), not {value}"
)]
pub struct IntervalError {
    pub flag: &'static str,
    pub value: f64,
}

/// `value` seconds, from the flag `flag`: positive, finite and at most [`MAX_INTERVAL_S`].
pub fn interval(flag: &'static str, value: f64) -> Result<Duration, IntervalError> {
    if value > 0.0 && value <= MAX_INTERVAL_S {
        Ok(Duration::from_secs_f64(value))
    } else {
        Err(IntervalError { flag, value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_are_positive_finite_and_bounded() {
        assert_eq!(interval("--every", 1.5), Ok(Duration::from_millis(1500)));
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY, 1e20] {
            let err = interval("--every", bad).unwrap_err();
            assert_eq!(err.flag, "--every");
            assert!(err.to_string().starts_with("--every must be"), "{err}");
        }
    }
}
