//! `replay`: run the KER/GER replay server, or query a running one.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use ker_runtime::access::{ClientArgs, ServerArgs};
use ker_runtime::metrics::MetricsArgs;
use replay::admin;
use replay::kaleidoscope::KerConfig;
use replay::rate_limiter::{InsertPolicy, RateLimiterConfig};
use replay::run::{RunConfig, Server};
use replay::sampler::SamplerConfig;
use replay::server::{Replay, ReplayConfig};
use replay::service::{MAX_DECODE_BYTES, MessageLimits};
use replay::shm::ShmConfig;
use replay::shm_payload::EpisodeHeader;
use replay::task::TaskTable;
use replay::wal::SyncPolicy;
use tokio_util::sync::CancellationToken;
use tonic_health::pb::health_check_response::ServingStatus;

#[derive(Parser)]
#[command(
    version,
    about = "KER/GER replay server: stores Fetch episodes with their KER reflections and serves HER + GER minibatches over gRPC"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per process: the size of the largest variant costs nothing worth a Box.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand)]
enum Command {
    /// Run the server until SIGINT or SIGTERM.
    // --tls-ca comes with the token's flag from the client side of the access flags, which
    // the learner also dials the replay server with; a replay server dials nothing.
    #[command(mut_arg("tls_ca", |a| a.hide(true)))]
    Serve(ServeArgs),
    /// Print a running server's statistics.
    Stats(StatsArgs),
    /// Print the shared-memory request header's layout as JSON (for the actors' test).
    ShmLayout,
    /// Ask a gRPC server (this one, or the learner) for its health; exit 0 only when SERVING.
    /// The probe containers' health checks run.
    Health(HealthArgs),
    /// Check a task file and list its tasks, or print the built-in table (the four Fetch-v4
    /// tasks) as a starting point for one.
    Tasks(TasksArgs),
}

#[derive(Args)]
struct TasksArgs {
    /// The task file to check (default: print the built-in table's TOML).
    file: Option<PathBuf>,
}

#[derive(Args)]
struct ServeArgs {
    /// Address to listen on (gRPC, with health and reflection); an address other than
    /// loopback needs TLS and a token, or --insecure-remote.
    #[arg(long, env = "REPLAY_LISTEN", default_value = "127.0.0.1:50051")]
    listen: SocketAddr,
    #[command(flatten)]
    access: ServerArgs,
    #[command(flatten)]
    metrics: MetricsArgs,
    /// The task table, a TOML file: which env ids episodes may be of, their dims, reward,
    /// GER and KER layout (`replay tasks` prints the built-in one, the four Fetch-v4 tasks).
    #[arg(long, env = "REPLAY_TASKS")]
    tasks: Option<PathBuf>,
    /// Transitions each task's table holds, KER copies included (DDPG+HER's buffer: 1e6).
    #[arg(long, default_value_t = 1_000_000)]
    capacity: u64,
    /// Longest episode accepted, in steps.
    #[arg(long, default_value_t = 1000)]
    max_episode_steps: usize,
    /// Largest batch (before GER) a client may request.
    #[arg(long, default_value_t = 65_536)]
    max_batch_size: u32,
    /// Largest gRPC message, and largest episode over shared memory, accepted, in bytes (a larger episode is refused: RESOURCE_EXHAUSTED over gRPC, an ack that says so over shared memory).
    #[arg(long, default_value_t = MessageLimits::default().max_decode_bytes)]
    max_message_bytes: usize,
    /// KER: trajectories stored per real episode, the real one included (authors: 16, the real episode, 7 reflections at θ ~ U(0, θmax) and the mirror of each); 1 turns KER off.
    #[arg(long, default_value_t = 16)]
    ker_trajectories: usize,
    /// KER: make half the trajectories the table's θ = 0 mirrors of the other half (the authors' code does; the count is then even); false: the real episode and reflections only (the paper's text).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    ker_mirror: bool,
    /// KER: refuse (and count) copies whose object or goal leaves the table where the real one did not.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    ker_workspace_check: bool,
    /// KER: where the reflections are made.
    #[arg(long, value_enum, default_value_t = KerAt::Insert)]
    ker_at: KerAt,
    /// HER: probability of replacing a goal by a future achieved goal (replay_k = 4).
    #[arg(long, default_value_t = 0.8)]
    her_future_p: f64,
    /// GER: jittered goals added per sampled transition (0 = GER off; never for FetchReach).
    #[arg(long, default_value_t = 4)]
    ger_copies: usize,
    /// GER: radius of the ball the goal offsets are drawn from, for every task (default:
    /// each task's own, its success threshold unless the task table says otherwise).
    #[arg(long)]
    ger_radius: Option<f64>,
    /// Rate limiter: real transitions stored before the first sample.
    #[arg(long, default_value_t = 100)]
    min_size: u64,
    /// Rate limiter: target sampled transitions per inserted real transition (paper: 40 × 256 / 50 = 204.8; 0 = no ratio).
    #[arg(long, default_value_t = 204.8)]
    samples_per_insert: f64,
    /// Rate limiter: how far either side may run ahead, in sampled transitions (default: 10 episodes' worth).
    #[arg(long, default_value_t = 102_400.0)]
    spi_tolerance: f64,
    /// Rate limiter: what an actor ahead of the learner meets.
    #[arg(long, value_enum, default_value_t = InsertPolicy::Wait)]
    insert_policy: InsertPolicy,
    /// How long a sample request waits for the rate limiter when it does not say, in ms.
    #[arg(long, default_value_t = 30_000)]
    sample_timeout_ms: u64,
    /// Seed for augmentation and unseeded sampling (default: from the OS).
    #[arg(long)]
    seed: Option<u64>,
    /// Keep the store in this directory: checkpoints (DIR/replay-N.ckpt, the newest two)
    /// every --checkpoint-interval-s and at shutdown, and the write-ahead log (DIR/wal/)
    /// between them; restored at start (default: no persistence).
    #[arg(long, env = "REPLAY_DATA_DIR")]
    data_dir: Option<PathBuf>,
    /// Seconds between checkpoints with --data-dir (0: only at shutdown, and the
    /// write-ahead log grows until then).
    #[arg(long, default_value_t = 300.0)]
    checkpoint_interval_s: f64,
    /// With --data-dir, when the write-ahead log is forced to disk: `always` (before every
    /// ack, shared by concurrent acks: a power loss loses nothing acknowledged), `interval`
    /// (every --wal-sync-interval-ms: a power loss may lose that window), `never` (the
    /// kernel's choice). A killed server loses nothing acknowledged under all three.
    #[arg(long, value_enum, default_value_t = SyncPolicy::Always)]
    wal_sync: SyncPolicy,
    /// Milliseconds between syncs with --wal-sync interval.
    #[arg(long, default_value_t = 100)]
    wal_sync_interval_ms: u64,
    /// Also take episodes from actors on this host over iceoryx2 shared memory (`ker-actor --transport shm`).
    #[arg(long)]
    shm: bool,
    /// Parse and check every flag, file and environment variable as a start would (the
    /// task file, TLS files and token, the limits), bind, restore and write nothing, and
    /// exit 0 if a start would get past them.
    #[arg(long)]
    check_config: bool,
    /// Shared memory: the iceoryx2 service name actors use (the event service adds /ready).
    #[arg(long, default_value = "ker/v1/episodes")]
    shm_service: String,
    /// Shared memory: actor processes admitted at once (each joining or leaving costs the server a scan proportional to this times --shm-max-in-flight).
    #[arg(long, default_value_t = 80)]
    shm_max_actors: usize,
    /// Shared memory: unanswered requests per actor, each of up to 16 episodes (an actor asking for more gets this many).
    #[arg(long, default_value_t = 4)]
    shm_max_in_flight: usize,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Table,
    Json,
}

#[derive(Args)]
struct StatsArgs {
    /// Server address.
    #[arg(long, env = "REPLAY_ADDR", default_value = "http://127.0.0.1:50051")]
    addr: String,
    /// Output format.
    #[arg(long, value_enum, default_value_t = Format::Table)]
    format: Format,
    #[command(flatten)]
    access: ClientArgs,
}

#[derive(Args)]
struct HealthArgs {
    /// Server address.
    #[arg(long, env = "REPLAY_ADDR", default_value = "http://127.0.0.1:50051")]
    addr: String,
    /// Service to ask about; empty means the server as a whole.
    #[arg(long, default_value = "")]
    service: String,
    /// Give up after this many milliseconds.
    #[arg(long, default_value_t = 2_000)]
    timeout_ms: u64,
    #[command(flatten)]
    access: ClientArgs,
}

/// Where KER's reflections are made (`--ker-at`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum KerAt {
    /// Each real episode's copies are stored beside it (the paper's method).
    Insert,
    /// Only real episodes are stored; each sampled transition is moved by one transform of
    /// the same set (the alternative the paper's footnote finds worse; for that ablation).
    Sample,
}

impl ServeArgs {
    fn config(&self) -> Result<ReplayConfig> {
        let tasks = match &self.tasks {
            Some(path) => TaskTable::load(path)?.leak(),
            None => TaskTable::builtin(),
        };
        let ker = KerConfig::with_trajectories(
            self.ker_trajectories,
            self.ker_mirror,
            self.ker_workspace_check,
        )?;
        let (stored, at_sample) = match self.ker_at {
            KerAt::Insert => (ker, None),
            KerAt::Sample => (
                KerConfig {
                    reflections: 0,
                    mirror: false,
                    ..ker
                },
                Some(ker),
            ),
        };
        Ok(ReplayConfig {
            capacity: self.capacity,
            max_episode_steps: self.max_episode_steps,
            max_batch_size: self.max_batch_size,
            ker: stored,
            sampler: SamplerConfig {
                future_p: self.her_future_p,
                ger_copies: self.ger_copies,
                ger_radius: self.ger_radius,
                ker: at_sample,
            },
            rate_limit: RateLimiterConfig {
                min_size: self.min_size,
                samples_per_insert: self.samples_per_insert,
                tolerance: self.spi_tolerance,
                insert_policy: self.insert_policy,
            },
            sample_timeout: Duration::from_millis(self.sample_timeout_ms),
            seed: self.seed,
            tasks,
        })
    }

    /// The whole process's settings, checked: the store's, persistence's, the transports'.
    fn run_config(&self) -> Result<RunConfig> {
        let checkpoint_every = if self.checkpoint_interval_s == 0.0 {
            None
        } else {
            let every = ker_runtime::process::interval(
                "--checkpoint-interval-s",
                self.checkpoint_interval_s,
            )
            .map_err(|e| anyhow::anyhow!("{e}, or 0 for a checkpoint only at shutdown"))?;
            Some(every)
        };
        anyhow::ensure!(
            (1..=MAX_DECODE_BYTES).contains(&self.max_message_bytes),
            "--max-message-bytes {} must be from 1 to {MAX_DECODE_BYTES} (the largest episode \
             the write-ahead log and checkpoints can hold and read back)",
            self.max_message_bytes
        );
        anyhow::ensure!(
            self.wal_sync != SyncPolicy::Interval || self.wal_sync_interval_ms > 0,
            "--wal-sync-interval-ms must be at least 1 with --wal-sync interval"
        );
        Ok(RunConfig {
            access: self.access.resolve(self.listen)?,
            replay: self.config()?,
            data_dir: self.data_dir.clone(),
            wal_sync: self.wal_sync,
            wal_sync_interval: Duration::from_millis(self.wal_sync_interval_ms),
            checkpoint_every,
            limits: MessageLimits {
                max_decode_bytes: self.max_message_bytes,
                ..MessageLimits::default()
            },
            shm: self.shm.then(|| self.shm_config()),
            metrics: self.metrics.metrics_listen.is_some(),
        })
    }

    fn shm_config(&self) -> ShmConfig {
        ShmConfig {
            service: self.shm_service.clone(),
            max_actors: self.shm_max_actors,
            max_in_flight: self.shm_max_in_flight,
            max_episode_bytes: self.max_message_bytes,
        }
    }
}

#[tokio::main]
async fn main() -> Result<()> {
    ker_runtime::process::init_tracing();
    match Cli::parse().command {
        Command::Serve(args) => run_server(args).await,
        Command::Stats(args) => print_stats(args).await,
        Command::ShmLayout => {
            println!(
                "{}",
                serde_json::to_string_pretty(&EpisodeHeader::layout())?
            );
            Ok(())
        }
        Command::Health(args) => check_health(args).await,
        Command::Tasks(args) => list_tasks(args),
    }
}

fn list_tasks(args: TasksArgs) -> Result<()> {
    let Some(path) = args.file else {
        print!("{}", TaskTable::builtin_toml());
        return Ok(());
    };
    let table = TaskTable::load(&path)?;
    for t in table.iter() {
        println!(
            "{}: obs {}, goal {}, action {}, success within {}, rewards {:?}, GER {:?} (radius {}), KER {}",
            t.env_id,
            t.obs_dim,
            t.goal_dim,
            t.action_dim,
            t.distance_threshold,
            t.reward,
            t.goal_augment,
            t.ger_radius,
            if t.ker.is_some() { "on" } else { "none" }
        );
    }
    Ok(())
}

async fn run_server(args: ServeArgs) -> Result<()> {
    // Before anything is bound or restored: a remote address without protection is refused.
    let config = args.run_config()?;
    if args.check_config {
        Replay::new(config.replay)?;
        println!(
            "replay: the configuration would start (--listen {})",
            args.listen
        );
        return Ok(());
    }
    // Before the tables exist: they take their metric handles when made.
    if let Some(addr) = args.metrics.metrics_listen {
        ker_runtime::metrics::install(addr)?;
    }
    let server = Server::open(config)?;
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .with_context(|| {
            format!(
                "cannot listen on {} (is another server there? pick one with --listen)",
                args.listen
            )
        })?;
    let shutdown = CancellationToken::new();
    ker_runtime::process::cancel_on_signal(shutdown.clone(), "stopping");
    Ok(server.run(listener, shutdown).await?)
}

async fn print_stats(args: StatsArgs) -> Result<()> {
    let (channel, token) = args.access.connect_lazy(&args.addr)?;
    let stats = admin::stats(channel, token, &args.addr).await?;
    match args.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&stats)?),
        Format::Table => print!("{}", admin::stats_table(&stats)),
    }
    Ok(())
}

async fn check_health(args: HealthArgs) -> Result<()> {
    let (channel, _) = args.access.connect_lazy(&args.addr)?;
    let timeout = Duration::from_millis(args.timeout_ms);
    let status = admin::health(channel, &args.addr, &args.service, timeout).await?;
    println!("{}", status.as_str_name());
    anyhow::ensure!(
        status == ServingStatus::Serving,
        "{} reports {:?} for service {:?}",
        args.addr,
        status,
        args.service
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flags_that_would_panic_stall_or_abort_the_server_are_refused_by_name() {
        for (flags, message) in [
            // An Instant past its range panics when a sample waits that long.
            (
                &["--sample-timeout-ms", "18446744073709551615"][..],
                "--sample-timeout-ms 18446744073709551615 is more than ten years",
            ),
            // NaN or infinity stalls every actor for good; a negative ratio turns it off.
            (
                &["--samples-per-insert", "NaN"],
                "--samples-per-insert NaN must be finite",
            ),
            (
                &["--samples-per-insert", "inf"],
                "--samples-per-insert inf must be finite",
            ),
            (
                &["--samples-per-insert=-1"],
                "--samples-per-insert -1 must be finite",
            ),
            // The ring is reserved whole at the first episode: past memory, that aborts.
            (&["--capacity", "1000000000000000"], "needs"),
            (
                &["--max-episode-steps", "0"],
                "--max-episode-steps must be at least 1",
            ),
            (
                &["--max-episode-steps", "18446744073709551615"],
                "cannot hold one real episode",
            ),
            (
                &["--ger-copies", "100000"],
                "--ger-copies 100000 is more than 1024",
            ),
            (
                &["--max-batch-size", "0"],
                "--max-batch-size must be at least 1",
            ),
        ] {
            let cli = Cli::try_parse_from(["replay", "serve"].iter().chain(flags)).unwrap();
            let Command::Serve(args) = cli.command else {
                panic!("parsed the wrong subcommand")
            };
            let err = args.config().unwrap().check().unwrap_err().to_string();
            assert!(err.contains(message), "{flags:?}: {err}");
        }
    }

    #[test]
    fn a_message_limit_past_what_the_store_reads_back_is_refused_by_name() {
        for (bytes, refused) in [("0", true), ("264241152", false), ("264241153", true)] {
            let cli =
                Cli::try_parse_from(["replay", "serve", "--max-message-bytes", bytes]).unwrap();
            let Command::Serve(args) = cli.command else {
                panic!("parsed the wrong subcommand")
            };
            match args.run_config() {
                Ok(_) => assert!(!refused, "{bytes} was taken"),
                Err(e) => {
                    assert!(refused, "{bytes}: {e}");
                    assert!(e.to_string().contains("--max-message-bytes"), "{e}");
                }
            }
        }
    }

    #[test]
    fn defaults_are_valid() {
        let cli = Cli::try_parse_from(["replay", "serve"]).unwrap();
        let Command::Serve(args) = cli.command else {
            panic!("parsed the wrong subcommand")
        };
        assert_eq!(args.config().unwrap(), ReplayConfig::default());
    }

    #[test]
    fn bad_values_get_clap_errors() {
        let err = Cli::try_parse_from(["replay", "serve", "--capacity", "lots"])
            .err()
            .expect("refused");
        assert!(err.to_string().contains("--capacity"), "{err}");
    }
}
