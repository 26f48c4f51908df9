//! `learner`: trains DDPG + HER on the replay server's batches and serves the policy.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use burn::prelude::Device;
use clap::{Parser, ValueEnum};
use ker_proto::access::{Authed, ServerArgs};
use ker_proto::v1 as pb;
use learner::checkpoint::{self, Checkpoint};
use learner::config::DdpgConfig;
use learner::ddpg::{Ddpg, Dims};
use learner::policy_service::{Publisher, serve};
use learner::prefetch;
use learner::progress::{CsvLog, EvalWindow, Row};
use pb::replay_service_client::ReplayServiceClient;
use tokio_util::sync::CancellationToken;
use tracing_subscriber::EnvFilter;

/// mimalloc keeps freed activation buffers for the next update (see learner/Cargo.toml).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DeviceKind {
    /// burn's pure-Rust CPU backend.
    Flex,
    /// burn's CUDA backend (needs a build with `--features cuda`).
    Cuda,
}

#[derive(Parser)]
#[command(
    version,
    about = "DDPG + HER learner: trains on HER + GER batches from the replay server and serves policy weights to the actors"
)]
struct Cli {
    /// Replay server to sample from.
    #[arg(long, env = "LEARNER_REPLAY", default_value = "http://127.0.0.1:50051")]
    replay: String,
    /// Address the policy service listens on (the actors' --learner); an address other than
    /// loopback needs TLS and a token, or --insecure-remote. The token and --tls-ca also
    /// serve the calls to --replay (an https:// address for TLS).
    #[arg(long, env = "LEARNER_LISTEN", default_value = "127.0.0.1:50052")]
    listen: SocketAddr,
    #[command(flatten)]
    access: ServerArgs,
    /// Task to train on (the replay table's env id).
    #[arg(long, default_value = "FetchPush-v4")]
    env: String,
    /// Folder for progress.csv and checkpoints/.
    #[arg(long, default_value = "runs/learner")]
    run_dir: PathBuf,
    /// TOML file overriding any DDPG hyper-parameter (see learner/src/config.rs for the fields).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Override one hyper-parameter after --config, in TOML syntax: `--set gamma=0.95`,
    /// `--set batch_size=512` (repeatable; fields and defaults in learner/src/config.rs).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Compute device.
    #[arg(long, value_enum, default_value_t = DeviceKind::Flex)]
    device: DeviceKind,
    /// Threads for the flex backend's matrix products (rayon's pool); 0 = one per core.
    /// Fewer leave cores to actors on the same machine.
    #[arg(long, env = "LEARNER_THREADS", default_value_t = 0)]
    threads: usize,
    /// Batches decoded ahead of the training step.
    #[arg(long, default_value_t = 4)]
    prefetch: usize,
    /// Seconds between progress rows (CSV and terminal).
    #[arg(long, default_value_t = 10.0)]
    log_interval_s: f64,
    /// Seconds between checkpoints (one is also written on exit).
    #[arg(long, default_value_t = 300.0)]
    checkpoint_interval_s: f64,
    /// Continue from the latest checkpoint in --run-dir.
    #[arg(long)]
    resume: bool,
    /// Stop after this many updates (0: no limit).
    #[arg(long, default_value_t = 0)]
    max_updates: u64,
    /// Stop once the replay server has stored this many real env steps (0: no limit).
    #[arg(long, default_value_t = 0)]
    max_env_steps: u64,
    /// Stop once a progress row's eval success reaches this (over >= --min-eval-episodes).
    #[arg(long)]
    stop_at_eval_success: Option<f64>,
    /// Eval episodes an eval success rate is averaged over (baselines: 10 test rollouts).
    #[arg(long, default_value_t = 10)]
    min_eval_episodes: u64,
}

fn device(kind: DeviceKind) -> Result<Device> {
    match kind {
        DeviceKind::Flex => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => Ok(Device::cuda(0)),
        #[cfg(not(feature = "cuda"))]
        DeviceKind::Cuda => bail!(
            "this learner was built without CUDA: rebuild with `cargo build --release -p learner --features cuda`"
        ),
    }
}

fn ddpg_config(cli: &Cli) -> Result<DdpgConfig> {
    let mut c = match &cli.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read --config {}", path.display()))?;
            DdpgConfig::from_toml(&text).with_context(|| format!("--config {}", path.display()))?
        }
        None => DdpgConfig::default(),
    };
    if !cli.set.is_empty() {
        c = c.with_overrides(&cli.set).context("--set")?;
    }
    if c.batch_size == 0 || c.publish_every == 0 || c.target_every == 0 {
        bail!("batch_size, publish_every and target_every must be positive");
    }
    Ok(c)
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        .with_env_filter(
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info")),
        )
        .init();
    let cli = Cli::parse();
    let config = ddpg_config(&cli)?;
    let device = device(cli.device)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads)
        .build_global()
        .context("--threads")?;
    std::fs::create_dir_all(&cli.run_dir)
        .with_context(|| format!("cannot create --run-dir {}", cli.run_dir.display()))?;
    let ckpt_dir = cli.run_dir.join("checkpoints");
    let resumed = if cli.resume {
        checkpoint::load_latest(&ckpt_dir)?
    } else {
        None
    };
    if cli.resume && resumed.is_none() {
        tracing::warn!(dir = %ckpt_dir.display(), "--resume: no checkpoint yet; starting fresh");
    }
    if let Some(ck) = &resumed
        && ck.env_id != cli.env
    {
        bail!(
            "the checkpoint in {} is for {}, not --env {}",
            ckpt_dir.display(),
            ck.env_id,
            cli.env
        );
    }

    let access = cli.access.resolve(cli.listen)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let replay = {
        let _guard = rt.enter();
        let (channel, token) = cli
            .access
            .client
            .connect_lazy(&cli.replay)
            .context("--replay")?;
        ReplayServiceClient::with_interceptor(channel, token)
    };
    let shutdown = CancellationToken::new();
    let publisher = Publisher::default();
    let listener = rt
        .block_on(tokio::net::TcpListener::bind(cli.listen))
        .with_context(|| {
            format!(
                "cannot listen on {} (pick another with --listen)",
                cli.listen
            )
        })?;
    tracing::info!(addr = %cli.listen, "policy service listening");
    let server = rt.spawn(serve(publisher.clone(), listener, access, shutdown.clone()));
    rt.spawn({
        let shutdown = shutdown.clone();
        async move {
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .expect("SIGTERM handler");
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
            tracing::info!("stopping: writing a checkpoint");
            shutdown.cancel();
        }
    });
    let mut batches = {
        let _guard = rt.enter();
        prefetch::spawn(
            replay.clone(),
            cli.replay.clone(),
            cli.env.clone(),
            config.batch_size,
            cli.prefetch,
            shutdown.clone(),
        )
    };
    let mut stats_client = replay;

    tracing::info!(replay = %cli.replay, env = %cli.env, "waiting for the first batch");
    let Some(first) = rt.block_on(async {
        tokio::select! { b = batches.recv() => b, _ = shutdown.cancelled() => None }
    }) else {
        return Ok(());
    };
    let dims = Dims {
        obs: first.observations.len() / first.rows,
        goal: first.goals.len() / first.rows,
        action: first.actions.len() / first.rows,
    };
    let (mut ddpg, mut version, elapsed_before) = match resumed {
        Some(ck) => {
            if ck.state.dims != dims {
                bail!(
                    "the checkpoint's dimensions {:?} do not match the replay server's {:?}",
                    ck.state.dims,
                    dims
                );
            }
            let (v, e) = (ck.policy_version, ck.elapsed_s);
            let d = Ddpg::restore(ck.state, ck.actor_optim, ck.critic_optim, &device)
                .map_err(anyhow::Error::msg)?;
            tracing::info!(updates = d.updates, version = v, "resumed from checkpoint");
            (d, v, e)
        }
        None => (Ddpg::new(config, dims, &device), 0, 0.0),
    };
    if version > 0 {
        publisher.publish(ddpg.policy(version, &cli.env));
    }

    let mut csv =
        CsvLog::open(&cli.run_dir.join("progress.csv")).context("cannot open progress.csv")?;
    let mut evals = EvalWindow::new(cli.min_eval_episodes);
    let started = Instant::now();
    let (mut last_log, mut last_ckpt) = (Instant::now(), Instant::now());
    let (mut wait, mut compute) = (Duration::ZERO, Duration::ZERO);
    let mut updates_at_log = ddpg.updates;
    let mut next = Some(first);
    let mut stop_reason = "stopped";
    let save = |ddpg: &Ddpg, version: u64| -> Result<()> {
        let (actor_optim, critic_optim) = ddpg.optimizer_bytes().map_err(anyhow::Error::msg)?;
        let ck = Checkpoint {
            format: checkpoint::FORMAT,
            env_id: cli.env.clone(),
            policy_version: version,
            elapsed_s: elapsed_before + started.elapsed().as_secs_f64(),
            state: ddpg.state(),
            actor_optim,
            critic_optim,
        };
        let path = checkpoint::save(&ckpt_dir, &ck)?;
        tracing::info!(path = %path.display(), updates = ddpg.updates, "checkpoint written");
        Ok(())
    };

    loop {
        let t0 = Instant::now();
        let batch = match next.take() {
            Some(b) => b,
            None => match rt.block_on(async {
                tokio::select! { b = batches.recv() => b, _ = shutdown.cancelled() => None }
            }) {
                Some(b) => b,
                None => break,
            },
        };
        let t1 = Instant::now();
        let losses = ddpg.update(&batch);
        let t2 = Instant::now();
        wait += t1 - t0;
        compute += t2 - t1;
        if ddpg.updates % ddpg.config.publish_every == 0 {
            version += 1;
            publisher.publish(ddpg.policy(version, &cli.env));
        }
        if cli.max_updates > 0 && ddpg.updates >= cli.max_updates {
            stop_reason = "reached --max-updates";
            break;
        }
        if last_ckpt.elapsed().as_secs_f64() >= cli.checkpoint_interval_s {
            save(&ddpg, version)?;
            last_ckpt = Instant::now();
        }
        if last_log.elapsed().as_secs_f64() >= cli.log_interval_s {
            let dt = last_log.elapsed().as_secs_f64();
            let t = rt
                .block_on(table_stats(&mut stats_client, &cli.env))
                .unwrap_or_default();
            let eval = evals.observe(&t);
            let row = Row {
                wall_s: elapsed_before + started.elapsed().as_secs_f64(),
                env_steps: t.inserted_real_transitions,
                updates: ddpg.updates,
                policy_version: version,
                eval_episodes: eval.map_or(0, |e| e.0),
                eval_success: eval.map(|e| e.1),
                train_success: if t.train_success_rate.is_nan() {
                    0.0
                } else {
                    t.train_success_rate
                },
                samples_per_insert: t.samples_per_insert,
                updates_per_s: (ddpg.updates - updates_at_log) as f64 / dt,
                wait_fraction: wait.as_secs_f64() / (wait + compute).as_secs_f64().max(1e-9),
            };
            csv.append(&row).context("cannot append to progress.csv")?;
            println!(
                "{:>7.0} s  env steps {:>8}  updates {:>7} ({:>5.1}/s, {:>3.0}% waiting)  policy v{:<5} eval {:>5}  train {:.2}  critic {:.4}  Q {:.2}",
                row.wall_s,
                row.env_steps,
                row.updates,
                row.updates_per_s,
                100.0 * row.wait_fraction,
                version,
                row.eval_success
                    .map_or("-".to_string(), |s| format!("{s:.2}")),
                row.train_success,
                losses.critic_loss,
                losses.q_mean
            );
            updates_at_log = ddpg.updates;
            (wait, compute) = (Duration::ZERO, Duration::ZERO);
            last_log = Instant::now();
            if cli.max_env_steps > 0 && row.env_steps >= cli.max_env_steps {
                stop_reason = "reached --max-env-steps";
                break;
            }
            if let (Some(goal), Some(s)) = (cli.stop_at_eval_success, row.eval_success)
                && s >= goal
            {
                stop_reason = "reached --stop-at-eval-success";
                break;
            }
        }
    }
    save(&ddpg, version)?;
    shutdown.cancel();
    let _ = rt.block_on(server);
    tracing::info!(
        reason = stop_reason,
        updates = ddpg.updates,
        "learner stopped"
    );
    Ok(())
}

/// The replay table's stats; None while the server is unreachable (the channel reconnects).
async fn table_stats(
    client: &mut ReplayServiceClient<Authed>,
    env_id: &str,
) -> Option<pb::TableStats> {
    let stats = client.stats(pb::StatsRequest {}).await.ok()?;
    stats
        .into_inner()
        .tables
        .into_iter()
        .find(|t| t.env_id == env_id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_parse_and_overrides_apply() {
        let cli =
            Cli::try_parse_from(["learner", "--set", "batch_size=1280", "--set", "gamma=0.9"])
                .unwrap();
        let c = ddpg_config(&cli).unwrap();
        assert_eq!((c.batch_size, c.gamma, c.polyak), (1280, 0.9, 0.95));
        assert_eq!(cli.env, "FetchPush-v4");
    }

    #[test]
    fn bad_settings_are_refused_with_the_fix() {
        let cli = Cli::try_parse_from(["learner", "--set", "batch_size=0"]).unwrap();
        assert!(
            ddpg_config(&cli)
                .unwrap_err()
                .to_string()
                .contains("must be positive")
        );
        let cli = Cli::try_parse_from(["learner", "--set", "lr=0.1"]).unwrap();
        let err = format!("{:#}", ddpg_config(&cli).unwrap_err());
        assert!(err.contains("actor_lr"), "{err}");
        #[cfg(not(feature = "cuda"))]
        assert!(
            device(DeviceKind::Cuda)
                .unwrap_err()
                .to_string()
                .contains("--features cuda")
        );
    }
}
