//! The checkpoint's cost against the store's size: a FetchPush table (the server's defaults:
//! KER's copies, `--capacity` transitions) filled with synthetic episodes to a fraction of
//! its capacity, then for each fill the checkpoint's size and the seconds to write it
//! (fsync and rename included) and to restore it (the whole-file check, then the load), as
//! the median of `--repeats`. Then, at the last fill, a restart against the log's length:
//! a checkpoint, `--log-episodes` real episodes logged after it (the write-ahead log with
//! the server's default fsync before every ack), and the seconds a fresh store takes to
//! restore the checkpoint and replay the log on top. Prints two Markdown tables.
//!
//! `cargo run --release --example checkpoint_cost -- --dir /path/on/the/data/disk`

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Parser;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::persistence;
use replay::rate_limiter::RateLimiterConfig;
use replay::server::{Replay, ReplayConfig};
use replay::synthetic;
use replay::task::TaskTable;
use replay::wal::SyncPolicy;

#[derive(Parser)]
#[command(about = "The replay checkpoint's size, write and restore time against the store's size")]
struct Args {
    /// Where the checkpoints are written (the disk a --data-dir would be on); emptied first.
    #[arg(long, default_value = "target/checkpoint-cost")]
    dir: PathBuf,
    /// Fractions of the table's capacity to measure at, ascending.
    #[arg(long, value_delimiter = ',', default_value = "0.125,0.25,0.5,1")]
    fills: Vec<f64>,
    /// Writes and restores per fill; the median is reported.
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    /// Steps per synthetic episode (FetchPush's: 50).
    #[arg(long, default_value_t = 50)]
    steps: usize,
    /// The table's capacity in stored transitions (the server's default: 1e6).
    #[arg(long, default_value_t = 1_000_000)]
    capacity: u64,
    /// Real episodes logged after the checkpoint, for the restart table, ascending.
    #[arg(long, value_delimiter = ',', default_value = "0,1000,4000,16000")]
    log_episodes: Vec<u64>,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    let task = TaskTable::builtin()
        .find("FetchPush-v4")
        .context("FetchPush-v4 in the built-in task table")?;
    // Inserts only: no samples-per-insert ratio to wait for.
    let config = ReplayConfig {
        rate_limit: RateLimiterConfig::off(),
        capacity: args.capacity,
        ..ReplayConfig::default()
    };
    let capacity = config.capacity;
    let replay = Replay::new(config.clone())?;
    let mut rng = SmallRng::seed_from_u64(1);
    println!(
        "| fill | real episodes | trajectories | store (MB in memory) | checkpoint (MB) | write (s) | restore (s) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for &fill in &args.fills {
        let target = (fill * capacity as f64) as u64;
        loop {
            let t = &replay.stats().tables;
            let held = t
                .first()
                .map_or(0, |t| t.real_transitions + t.augmented_transitions);
            if held >= target.min(capacity - capacity / 50) {
                break;
            }
            let ack = replay
                .insert(synthetic::episode(task, args.steps, &mut rng))
                .await;
            anyhow::ensure!(ack.error_code == 0, "insert refused: {}", ack.error);
        }
        let (mut writes, mut restores, mut bytes) = (Vec::new(), Vec::new(), 0);
        for _ in 0..args.repeats {
            let _ = std::fs::remove_dir_all(&args.dir);
            let started = Instant::now();
            let written = persistence::write(&replay, &args.dir)?;
            writes.push(started.elapsed().as_secs_f64());
            bytes = written.bytes;
            let fresh = Replay::new(config.clone())?;
            let started = Instant::now();
            persistence::restore(&fresh, &args.dir)?.context("the checkpoint just written")?;
            restores.push(started.elapsed().as_secs_f64());
        }
        let t = &replay.stats().tables[0];
        println!(
            "| {fill} | {} | {} | {:.0} | {:.1} | {:.3} | {:.3} |",
            t.real_episodes,
            t.real_episodes + t.augmented_episodes,
            t.memory_bytes as f64 / 1e6,
            bytes as f64 / 1e6,
            median(writes),
            median(restores),
        );
    }
    restart_table(&replay, &config, &args, task).await?;
    let _ = std::fs::remove_dir_all(&args.dir);
    Ok(())
}

/// The restart against the log's length: for each count, a checkpoint of `replay` as it
/// stands, that many real episodes logged after it, and a fresh store's restore of both.
async fn restart_table(
    replay: &Replay,
    config: &ReplayConfig,
    args: &Args,
    task: &replay::task::Task,
) -> Result<()> {
    println!();
    println!(
        "| real episodes in the log | log (MB) | restore: checkpoint + log (s) | of which the log (s) |"
    );
    println!("| --- | --- | --- | --- |");
    let mut rng = SmallRng::seed_from_u64(2);
    let _ = std::fs::remove_dir_all(&args.dir);
    let (_, log) = persistence::open(replay, &args.dir, SyncPolicy::Always)?;
    let mut without_log = None;
    for &count in &args.log_episodes {
        persistence::write(replay, &args.dir)?;
        for _ in 0..count {
            let ack = replay
                .insert(synthetic::episode(task, args.steps, &mut rng))
                .await;
            anyhow::ensure!(ack.error_code == 0, "insert refused: {}", ack.error);
        }
        // The segments the newest checkpoint's restore reads (older ones stay for the
        // checkpoint before it).
        let newest = persistence::checkpoints(&args.dir)?
            .last()
            .map_or(0, |(n, _)| *n);
        let log_bytes: u64 = replay::wal::segments(&args.dir)?
            .iter()
            .filter(|(n, _)| *n >= newest)
            .filter_map(|(_, p)| std::fs::metadata(p).ok())
            .map(|m| m.len())
            .sum();
        let fresh = Replay::new(config.clone())?;
        let started = Instant::now();
        let summary =
            persistence::restore(&fresh, &args.dir)?.context("the checkpoint just written")?;
        let seconds = started.elapsed().as_secs_f64();
        anyhow::ensure!(
            summary.logged == count,
            "the restore replayed {} logged episodes, not {count}",
            summary.logged
        );
        let base = *without_log.get_or_insert(seconds);
        println!(
            "| {count} | {:.1} | {seconds:.3} | {:.3} |",
            log_bytes as f64 / 1e6,
            seconds - base
        );
    }
    drop(log);
    Ok(())
}
