//! `learner`: trains DDPG, SAC or TQC on the replay server's batches and serves the policy.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use burn::prelude::Device;
use clap::{Args, Parser, Subcommand, ValueEnum};
use ker_proto::v1::replay_service_client::ReplayServiceClient;
use ker_runtime::access::ServerArgs;
use ker_runtime::metrics::MetricsArgs;
use learner::config::{Algo, LearnerConfig};
use learner::run::{Learner, RunConfig};
use learner::trainer::{Limits, Schedule};
use tokio::runtime::Runtime;
use tokio_util::sync::CancellationToken;

/// mimalloc keeps freed activation buffers for the next update (see learner/Cargo.toml).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
enum DeviceKind {
    /// burn's pure-Rust CPU backend.
    Flex,
    /// burn's CUDA backend (needs a build with `--features cuda`).
    Cuda,
    /// burn's Vulkan backend on the first GPU (needs a build with `--features vulkan`).
    Vulkan,
}

#[derive(Parser)]
#[command(
    version,
    about = "DDPG, SAC or TQC learner: trains on HER + GER batches from the replay server and serves policy weights to the actors",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    /// Without a subcommand: train.
    #[command(flatten)]
    train: Train,
}

#[derive(Subcommand)]
enum Command {
    /// Write the latest checkpoint's policy as one safetensors file, for numpy, torch or
    /// `ker-actor evaluate` (its layout: learner/src/export.rs, docs/operations.md).
    Export(Export),
}

#[derive(Args)]
struct Export {
    /// The run's checkpoints folder (RUN/checkpoints, the one holding LATEST), or the run
    /// folder itself.
    #[arg(long)]
    checkpoint: PathBuf,
    /// The file to write (replaced whole).
    #[arg(long, default_value = "policy.safetensors")]
    out: PathBuf,
}

/// The training run's flags.
#[derive(Args)]
struct Train {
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
    #[command(flatten)]
    metrics: MetricsArgs,
    /// Task to train on (the replay table's env id).
    #[arg(long, default_value = "FetchPush-v4")]
    env: String,
    /// Folder for progress.csv and checkpoints/.
    #[arg(long, default_value = "runs/learner")]
    run_dir: PathBuf,
    /// The training step: its hyper-parameters' defaults are this algorithm's (default:
    /// the --config file's `algo`, else ddpg).
    #[arg(long, value_enum)]
    algo: Option<Algo>,
    /// TOML file overriding any hyper-parameter (see learner/src/config.rs for the fields).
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
    /// No TensorBoard event files (by default each progress row also goes to
    /// RUN/tensorboard/learner/, for `tensorboard --logdir runs/`).
    #[arg(long)]
    no_tensorboard: bool,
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
    /// Parse and check every flag, file and environment variable as a start would (the
    /// hyper-parameters, the device, TLS files and token, the checkpoint to resume), bind
    /// and write nothing, and exit 0 if a start would get past them.
    #[arg(long)]
    check_config: bool,
    /// Seeds the networks' initialisation and the replay server's draws for this learner
    /// (default: from the OS). The interleaving of actors and learner is not seeded, so
    /// two runs with one seed start alike and then drift apart.
    #[arg(long)]
    seed: Option<u64>,
}

fn device(kind: DeviceKind) -> Result<Device> {
    match kind {
        DeviceKind::Flex => Ok(Device::flex()),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => answering(
            Device::cuda(0),
            "--device cuda: no CUDA GPU answered",
            "are the NVIDIA driver and libcuda installed, and does nvidia-smi see the GPU?",
        ),
        #[cfg(not(feature = "cuda"))]
        DeviceKind::Cuda => bail!(
            "this learner was built without CUDA: rebuild with `cargo build --release --workspace --all-targets --features learner/cuda`"
        ),
        #[cfg(feature = "vulkan")]
        DeviceKind::Vulkan => answering(
            Device::vulkan(burn::tensor::DeviceKind::DefaultDevice),
            "--device vulkan: no Vulkan GPU answered",
            "is libvulkan.so.1 installed and the GPU driver's Vulkan ICD visible?",
        ),
        #[cfg(not(feature = "vulkan"))]
        DeviceKind::Vulkan => bail!(
            "this learner was built without Vulkan: rebuild with `cargo build --release --workspace --all-targets --features learner/vulkan`"
        ),
    }
}

/// A GPU device once it has computed something: burn opens it lazily and panics where no
/// adapter or driver answers, so the first use is made here, where that panic becomes an
/// error naming the device instead of a crash mid-run.
#[cfg(any(feature = "vulkan", feature = "cuda"))]
fn answering(device: Device, failed: &str, hint: &str) -> Result<Device> {
    use burn::prelude::{Tensor, TensorData};
    let probe = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        Tensor::<1>::from_data(TensorData::new(vec![1.0f32], [1]), &device).into_data()
    }));
    match probe {
        Ok(_) => Ok(device),
        Err(panic) => {
            let why = panic
                .downcast_ref::<String>()
                .map(String::as_str)
                .or_else(|| panic.downcast_ref::<&str>().copied())
                .unwrap_or("no message");
            bail!("{failed} ({why}); {hint}")
        }
    }
}

fn learner_config(cli: &Train) -> Result<LearnerConfig> {
    let mut c = match &cli.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("cannot read --config {}", path.display()))?;
            LearnerConfig::from_toml(&text, cli.algo)
                .with_context(|| format!("--config {}", path.display()))?
        }
        None => LearnerConfig::defaults(cli.algo.unwrap_or_default()),
    };
    if !cli.set.is_empty() {
        c = c.with_overrides(&cli.set).context("--set")?;
    }
    c.check().context("the hyper-parameters")?;
    Ok(c)
}

/// How often progress rows and checkpoints are due.
fn schedule(cli: &Train) -> Result<Schedule> {
    use ker_runtime::process::interval;
    Ok(Schedule {
        progress_every: interval("--log-interval-s", cli.log_interval_s)?,
        checkpoint_every: interval("--checkpoint-interval-s", cli.checkpoint_interval_s)?,
    })
}

/// The run's settings from the flags, checked: the hyper-parameters, the device, the
/// schedule, access. Needs `rt` entered (the replay client's channel).
fn run_config(cli: &Train) -> Result<RunConfig> {
    let (channel, token) = cli
        .access
        .client
        .connect_lazy(&cli.replay)
        .context("--replay")?;
    Ok(RunConfig {
        hparams: learner_config(cli)?,
        device: device(cli.device)?,
        schedule: schedule(cli)?,
        access: cli.access.resolve(cli.listen)?,
        env_id: cli.env.clone(),
        run_dir: cli.run_dir.clone(),
        resume: cli.resume,
        replay: ReplayServiceClient::with_interceptor(channel, token),
        replay_addr: cli.replay.clone(),
        prefetch: cli.prefetch,
        seed: cli.seed,
        limits: Limits {
            max_updates: cli.max_updates,
            max_env_steps: cli.max_env_steps,
            stop_at_eval_success: cli.stop_at_eval_success,
        },
        min_eval_episodes: cli.min_eval_episodes,
        tensorboard: !cli.no_tensorboard,
        metrics: cli.metrics.metrics_listen.is_some(),
    })
}

/// `--check-config`: what a start reads and refuses, without binding or writing.
fn check_config(cli: &Train, rt: &Runtime) -> Result<()> {
    let _guard = rt.enter();
    Learner::check(&run_config(cli)?)?;
    println!(
        "learner: the configuration would start (--env {}, --listen {}, --replay {})",
        cli.env, cli.listen, cli.replay
    );
    Ok(())
}

fn main() -> Result<()> {
    ker_runtime::process::init_tracing();
    let cli = match Cli::parse() {
        Cli {
            command: Some(Command::Export(e)),
            ..
        } => return export(&e),
        Cli { train, .. } => train,
    };
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    if cli.check_config {
        return check_config(&cli, &rt);
    }
    let _guard = rt.enter();
    let config = run_config(&cli)?;
    rayon::ThreadPoolBuilder::new()
        .num_threads(cli.threads)
        .start_handler(|_| learner::denormals::flush_to_zero())
        .build_global()
        .context("--threads")?;
    // The training loop runs on this thread, between the pool's parallel parts.
    learner::denormals::flush_to_zero();
    let learner = Learner::open(config)?;
    if let Some(addr) = cli.metrics.metrics_listen {
        ker_runtime::metrics::install(addr)?;
    }
    let listener = rt
        .block_on(tokio::net::TcpListener::bind(cli.listen))
        .with_context(|| {
            format!(
                "cannot listen on {} (pick another with --listen)",
                cli.listen
            )
        })?;
    tracing::info!(addr = %cli.listen, "policy service listening");
    let shutdown = CancellationToken::new();
    ker_runtime::process::cancel_on_signal(shutdown.clone(), "stopping: writing a checkpoint");
    if let Some((reason, updates)) =
        learner.run(&rt, listener, shutdown, |progress| println!("{progress}"))?
    {
        tracing::info!(%reason, updates, "learner stopped");
    }
    Ok(())
}

fn export(e: &Export) -> Result<()> {
    let policy = learner::export::from_checkpoint(&e.checkpoint, &e.out)?;
    println!(
        "{}: the {} policy of version {} ({} updates)",
        e.out.display(),
        policy.env_id,
        policy.version,
        policy.updates
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use learner::agent::Agent;
    use learner::batch::Dims;
    use learner::checkpoint::{self, Checkpoint};
    use learner::ddpg::Ddpg;

    #[test]
    fn export_is_a_subcommand_and_training_flags_do_not_mix_with_it() {
        let cli = Cli::try_parse_from(["learner", "export", "--checkpoint", "runs/x"]).unwrap();
        assert!(
            matches!(cli.command, Some(Command::Export(ref e)) if e.out == std::path::Path::new("policy.safetensors"))
        );
        assert!(Cli::try_parse_from(["learner", "--env", "FetchReach-v4", "export"]).is_err());
        assert!(
            Cli::try_parse_from(["learner", "export"]).is_err(),
            "--checkpoint is required"
        );
    }

    #[test]
    fn defaults_parse_and_overrides_apply() {
        let cli =
            Cli::try_parse_from(["learner", "--set", "batch_size=1280", "--set", "gamma=0.9"])
                .unwrap()
                .train;
        let c = learner_config(&cli).unwrap();
        assert_eq!((c.batch_size, c.gamma, c.polyak), (1280, 0.9, 0.95));
        assert_eq!(cli.env, "FetchPush-v4");
    }

    #[test]
    fn bad_settings_are_refused_with_the_fix() {
        let cli = Cli::try_parse_from(["learner", "--set", "batch_size=0"])
            .unwrap()
            .train;
        let err = format!("{:#}", learner_config(&cli).unwrap_err());
        assert!(err.contains("must be positive"), "{err}");
        let cli = Cli::try_parse_from(["learner", "--set", "lr=0.1"])
            .unwrap()
            .train;
        let err = format!("{:#}", learner_config(&cli).unwrap_err());
        assert!(err.contains("actor_lr"), "{err}");
        #[cfg(not(feature = "cuda"))]
        assert!(
            device(DeviceKind::Cuda)
                .unwrap_err()
                .to_string()
                .contains("--features learner/cuda")
        );
        #[cfg(not(feature = "vulkan"))]
        assert!(
            device(DeviceKind::Vulkan)
                .unwrap_err()
                .to_string()
                .contains("--features learner/vulkan")
        );
    }

    #[test]
    fn resuming_refuses_other_hyper_parameters_and_passes_over_damage() {
        let run_dir = std::env::temp_dir().join(format!("learner-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run_dir);
        let dims = Dims {
            obs: 4,
            goal: 2,
            action: 2,
        };
        let ddpg = Ddpg::new(LearnerConfig::default(), dims, &Device::flex());
        let dir = run_dir.join("checkpoints");
        let ck = Checkpoint {
            env_id: "FetchPush-v4".into(),
            policy_version: 1,
            elapsed_s: 0.0,
            state: ddpg.snapshot().unwrap(),
        };
        checkpoint::save(&dir, &ck).unwrap();
        let rt = tokio::runtime::Runtime::new().unwrap();
        let _guard = rt.enter();
        let config = |extra: &[&str]| {
            let mut args = vec!["learner", "--run-dir", run_dir.to_str().unwrap()];
            args.extend_from_slice(extra);
            run_config(&Cli::try_parse_from(args).unwrap().train).unwrap()
        };
        let open = |extra: &[&str]| Learner::open(config(&[&["--resume"], extra].concat()));
        // A fresh run in the folder would mix its checkpoints and progress rows with these.
        let err = Learner::open(config(&[]))
            .err()
            .expect("a used folder")
            .to_string();
        assert!(
            err.contains("holds a run's checkpoints: add --resume"),
            "{err}"
        );
        let version = |l: Learner| l.resumed().map(|c| c.policy_version);
        assert_eq!(version(open(&[]).unwrap()), Some(1));
        let err = open(&["--set", "gamma=0.9"])
            .err()
            .expect("other hyper-parameters are refused")
            .to_string();
        assert!(err.contains("gamma = 0.98 (asked: 0.9)"), "{err}");

        // A damaged newest checkpoint: the resume takes the one before and sets it aside.
        let mut newer = ck.clone();
        newer.state.updates = 5;
        newer.policy_version = 2;
        let newest = checkpoint::save(&dir, &newer).unwrap();
        let state = newest.join("state.safetensors");
        let mut bytes = std::fs::read(&state).unwrap();
        bytes[100] ^= 1;
        std::fs::write(&state, &bytes).unwrap();
        // --check-config reads and writes nothing: the damaged one stays where it is.
        Learner::check(&config(&["--resume"])).unwrap();
        assert!(newest.exists());
        assert_eq!(version(open(&[]).unwrap()), Some(1));
        assert!(!newest.exists());
        assert!(dir.join("damaged-checkpoint-000000000005").exists());

        // Nothing good left: refused, naming the folder.
        let only = dir.join("checkpoint-000000000000").join("critic_optim.bin");
        std::fs::write(&only, b"not burn's record").unwrap();
        let err = open(&[]).err().expect("no good checkpoint").to_string();
        assert!(
            err.contains("no checkpoint in") && err.contains("critic_optim.bin"),
            "{err}"
        );
        let _ = std::fs::remove_dir_all(&run_dir);
    }
}
