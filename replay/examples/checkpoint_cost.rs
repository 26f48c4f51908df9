//! The checkpoint's cost against the store's size: a FetchPush table (the server's defaults:
//! KER's copies, 1e6 transitions) filled with synthetic episodes to a fraction of its
//! capacity, then for each fill the checkpoint's size and the seconds to write it (fsync
//! and rename included) and to restore it (the whole-file check, then the load), as the
//! median of `--repeats`. Prints a Markdown table.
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
        ..ReplayConfig::default()
    };
    let capacity = config.capacity;
    let replay = Replay::new(config.clone())?;
    let mut rng = SmallRng::seed_from_u64(1);
    println!(
        "| fill | real episodes | trajectories | store (MB in memory) | checkpoint (MB) | write (s) | restore (s) |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- |");
    for fill in args.fills {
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
    let _ = std::fs::remove_dir_all(&args.dir);
    Ok(())
}
