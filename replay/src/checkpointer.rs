//! The interval checkpoint (`--checkpoint-interval-s`): a task that writes a checkpoint of
//! the whole store every period until stopped. A write runs on the blocking pool, so inserts
//! and samples go on meanwhile (the store's own locks are taken one table at a time); a
//! failed write is logged and the previous checkpoint, with the log since, stays good.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::persistence;
use crate::server::Replay;

/// Writes a checkpoint of `replay` into `dir` every `every`, the first one period from now,
/// until `stop`. A write under way when `stop` comes is finished, not cut.
pub fn spawn(
    replay: Arc<Replay>,
    dir: PathBuf,
    every: Duration,
    stop: CancellationToken,
) -> JoinHandle<()> {
    tokio::spawn(async move {
        let mut ticks = tokio::time::interval_at(tokio::time::Instant::now() + every, every);
        loop {
            tokio::select! {
                _ = ticks.tick() => {}
                _ = stop.cancelled() => return,
            }
            let (replay, dir) = (replay.clone(), dir.clone());
            match tokio::task::spawn_blocking(move || persistence::write(&replay, &dir)).await {
                Ok(Ok(_)) => {}
                Ok(Err(e)) => {
                    tracing::error!(error = %e, "replay checkpoint failed; the previous one stays")
                }
                Err(e) => tracing::error!(error = %e, "replay checkpoint task failed"),
            }
        }
    })
}
