//! One replay server process as library calls, so that `main` only parses flags:
//! [`Server::open`] builds the store and restores it from its data directory (before
//! anything listens, so no client sees a half-restored store), and [`Server::run`] serves it
//! on a listener the caller bound, beside the shared-memory transport and the interval
//! checkpoint, until `shutdown`; then it stops the transports and writes a last checkpoint.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use ker_runtime::access::{ServeError, ServerAccess};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;

use crate::error::{PersistError, ShmError};
use crate::server::{ConfigError, Replay, ReplayConfig};
use crate::service::{MessageLimits, serve};
use crate::shm::{ShmConfig, ShmListener};
use crate::wal::{SyncPolicy, Wal};
use crate::{checkpointer, persistence};

/// Everything a replay server process runs with.
#[derive(Debug, Clone)]
pub struct RunConfig {
    /// The store: tables, KER, the sampler, the rate limiter.
    pub replay: ReplayConfig,
    /// Where checkpoints and the write-ahead log live; None: nothing survives the process.
    pub data_dir: Option<PathBuf>,
    /// When the log's writes are made durable, and the period of `SyncPolicy::Interval`.
    pub wal_sync: SyncPolicy,
    pub wal_sync_interval: Duration,
    /// The interval checkpoint's period; None: a checkpoint only at shutdown.
    pub checkpoint_every: Option<Duration>,
    /// The gRPC messages' size limits.
    pub limits: MessageLimits,
    /// Who may call (TLS, the token).
    pub access: ServerAccess,
    /// The shared-memory transport beside gRPC; None: gRPC only.
    pub shm: Option<ShmConfig>,
    /// Whether Prometheus's exporter is installed, so the store's gauges are refreshed.
    pub metrics: bool,
}

/// Why the server could not start or did not stop cleanly; each message says what to fix.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Persist(#[from] PersistError),
    #[error("cannot start the shared-memory transport (--shm): {0}")]
    Shm(#[from] ShmError),
    #[error(transparent)]
    Serve(#[from] ServeError),
    #[error("a shutdown task failed: {0}")]
    Join(#[from] tokio::task::JoinError),
}

/// A store restored and ready to serve.
pub struct Server {
    replay: Arc<Replay>,
    config: RunConfig,
    /// The log restored stores append to; its syncer starts with `run`.
    wal: Option<Arc<Wal>>,
}

impl Server {
    /// Builds the store and, with a data directory, restores it from the newest checkpoint
    /// that checks out and the log after it (`persistence::open`).
    pub fn open(config: RunConfig) -> Result<Self, RunError> {
        let replay = Arc::new(Replay::new(config.replay.clone())?);
        let mut wal = None;
        if let Some(dir) = &config.data_dir {
            let (restored, log) = persistence::open(&replay, dir, config.wal_sync)?;
            match restored {
                Some(s) => tracing::info!(
                    tables = s.tables,
                    checkpointed = s.episodes,
                    logged = s.logged,
                    "store restored from {}",
                    dir.display()
                ),
                None => tracing::info!(
                    "no checkpoint or log in {} yet; starting empty",
                    dir.display()
                ),
            }
            wal = Some(log);
        }
        Ok(Self {
            replay,
            config,
            wal,
        })
    }

    /// The store, for callers that drive it beside the transports (tests, benchmarks).
    pub fn replay(&self) -> &Arc<Replay> {
        &self.replay
    }

    /// Serves the store on `listener` (and over shared memory when configured) until
    /// `shutdown`, then writes a last checkpoint. In-flight calls finish first.
    pub async fn run(
        self,
        listener: TcpListener,
        shutdown: CancellationToken,
    ) -> Result<(), RunError> {
        let Self {
            replay,
            config,
            wal,
        } = self;
        if config.metrics {
            let replay = replay.clone();
            crate::metrics::spawn_refresh(move || replay.stats(), shutdown.clone());
        }
        if let Some(wal) = &wal
            && config.wal_sync == SyncPolicy::Interval
        {
            wal.spawn_syncer(config.wal_sync_interval, shutdown.clone());
        }
        if let Ok(local) = listener.local_addr() {
            tracing::info!(addr = %local, config = ?replay.config(), "replay server listening");
        }
        let shm = match config.shm {
            Some(shm) => Some(ShmListener::start(replay.clone(), shm, shutdown.clone())?),
            None => None,
        };
        if let (Some(dir), Some(every)) = (&config.data_dir, config.checkpoint_every) {
            checkpointer::spawn(replay.clone(), dir.clone(), every, shutdown.clone());
        }
        let served = serve(
            replay.clone(),
            listener,
            config.limits,
            config.access,
            shutdown.clone().cancelled_owned(),
        )
        .await;
        shutdown.cancel();
        if let Some(shm) = shm {
            tokio::task::spawn_blocking(move || shm.join()).await?;
        }
        if let Some(dir) = config.data_dir {
            tokio::task::spawn_blocking(move || persistence::write(&replay, &dir)).await??;
        }
        served?;
        tracing::info!("replay server stopped");
        Ok(())
    }
}
