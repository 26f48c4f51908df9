//! Soak: a real `replay serve` on a loopback port under `--connections` actor streams of
//! synthetic FetchPush episodes (each its own TCP connection) and one learner-like
//! SampleStream, for `--minutes`; prints inserts, samples and the server's resident memory
//! per interval, then whether the last interval's throughput is within 10 % of the first
//! full one's and memory flat once the table is full.
//!
//! `cargo build --release && cargo run --release --example soak -- --minutes 10`

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use clap::Parser;
use ker_proto::v1 as pb;
use pb::replay_service_client::ReplayServiceClient;
use replay::synthetic;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

mod common;
use common::Serve;

#[derive(Parser)]
#[command(
    about = "Soak the replay server: many actor streams and a sampling learner, throughput and memory over time"
)]
struct Args {
    /// The server binary to start.
    #[arg(long, default_value = "target/release/replay")]
    replay_bin: String,
    /// How long to run, minutes.
    #[arg(long, default_value_t = 10.0)]
    minutes: f64,
    /// Seconds per reported interval.
    #[arg(long, default_value_t = 60.0)]
    interval_s: f64,
    /// Actor connections, one Insert stream each.
    #[arg(long, default_value_t = 64)]
    connections: usize,
    /// Unacknowledged episodes per connection.
    #[arg(long, default_value_t = 4)]
    in_flight: usize,
    /// Learner batch size.
    #[arg(long, default_value_t = 256)]
    batch: u32,
    /// The table's capacity in transitions (KER copies included): small enough to fill in
    /// the first interval, so the rest runs at capacity with eviction.
    #[arg(long, default_value_t = 1_000_000)]
    capacity: u64,
    /// Extra flags for `replay serve` (e.g. --samples-per-insert=204.8).
    #[arg(long, allow_hyphen_values = true, num_args = 0..)]
    serve_args: Vec<String>,
}

fn rss_mb(pid: u32) -> f64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap_or_default();
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .unwrap_or(0.0);
    kb / 1024.0
}

async fn actor(
    addr: String,
    id: usize,
    in_flight: usize,
    acked: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let mut client = ReplayServiceClient::connect(addr).await?;
    let pool = synthetic::actor_pool(&format!("soak-{id}"), id as u64);
    let (tx, rx) = mpsc::channel(in_flight);
    let mut acks = client.insert(ReceiverStream::new(rx)).await?.into_inner();
    let mut sent = 0u64;
    for e in pool.iter().cycle().take(in_flight) {
        sent += 1;
        tx.send(pb::Episode {
            sequence: sent,
            ..e.clone()
        })
        .await?;
    }
    while let Some(ack) = acks.message().await? {
        if ack.error_code != 0 {
            bail!("episode refused: {}", ack.error);
        }
        acked.fetch_add(1, Ordering::Relaxed);
        if stop.load(Ordering::Relaxed) {
            break;
        }
        sent += 1;
        tx.send(pb::Episode {
            sequence: sent,
            ..pool[sent as usize % pool.len()].clone()
        })
        .await?;
    }
    Ok(())
}

async fn learner(
    addr: String,
    batch: u32,
    batches: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let mut client = ReplayServiceClient::connect(addr)
        .await?
        .max_decoding_message_size(256 << 20);
    while !stop.load(Ordering::Relaxed) {
        let request = pb::SampleRequest {
            env_id: "FetchPush-v4".into(),
            batch_size: batch,
            seed: 0,
            timeout_ms: 5_000,
        };
        let mut stream = client
            .sample_stream(pb::SampleStreamRequest {
                request: Some(request),
                count: 0,
            })
            .await?
            .into_inner();
        while let Ok(Some(_)) = stream.message().await {
            batches.fetch_add(1, Ordering::Relaxed);
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
        }
    }
    Ok(())
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    let mut serve_args = vec!["--capacity".to_owned(), args.capacity.to_string()];
    serve_args.extend(args.serve_args.iter().cloned());
    let server = Serve::start(&args.replay_bin, &serve_args).await?;
    let pid = server.pid();
    let addr = server.addr.clone();
    let listen = addr.trim_start_matches("http://").to_owned();

    let (acked, batches, stop) = (
        Arc::new(AtomicU64::new(0)),
        Arc::new(AtomicU64::new(0)),
        Arc::new(AtomicBool::new(false)),
    );
    let mut tasks = Vec::new();
    for id in 0..args.connections {
        tasks.push(tokio::spawn(actor(
            addr.clone(),
            id,
            args.in_flight,
            acked.clone(),
            stop.clone(),
        )));
    }
    tasks.push(tokio::spawn(learner(
        addr.clone(),
        args.batch,
        batches.clone(),
        stop.clone(),
    )));

    println!(
        "{} actor connections + 1 learner (batch {}) on {listen}, capacity {} transitions, {} min",
        args.connections, args.batch, args.capacity, args.minutes
    );
    println!(
        "{:>7} {:>12} {:>14} {:>14} {:>12} {:>10}",
        "minute", "episodes/s", "transitions/s", "batches/s", "stored tr", "RSS MB"
    );
    let mut client = ReplayServiceClient::connect(addr.clone()).await?;
    let interval = Duration::from_secs_f64(args.interval_s);
    let end = Instant::now() + Duration::from_secs_f64(args.minutes * 60.0);
    let (mut last_acked, mut last_batches) = (0, 0);
    let mut rows: Vec<(f64, f64, f64, bool)> = Vec::new();
    let mut at = Instant::now();
    while Instant::now() < end {
        tokio::time::sleep(interval.min(end - Instant::now())).await;
        let secs = at.elapsed().as_secs_f64();
        at = Instant::now();
        let (a, b) = (
            acked.load(Ordering::Relaxed),
            batches.load(Ordering::Relaxed),
        );
        let stats = client.stats(pb::StatsRequest {}).await?.into_inner();
        let stored = stats
            .tables
            .first()
            .map_or(0, |t| t.real_transitions + t.augmented_transitions);
        let full = stored as f64 >= 0.95 * args.capacity as f64;
        let (eps, bps, rss) = (
            (a - last_acked) as f64 / secs,
            (b - last_batches) as f64 / secs,
            rss_mb(pid),
        );
        println!(
            "{:>7.1} {:>12.0} {:>14.0} {:>14.1} {:>12} {:>10.1}",
            rows.len() as f64 * args.interval_s / 60.0 + secs / 60.0,
            eps,
            eps * 50.0,
            bps,
            stored,
            rss
        );
        rows.push((eps, bps, rss, full));
        (last_acked, last_batches) = (a, b);
    }
    stop.store(true, Ordering::Relaxed);
    for t in tasks {
        t.abort();
    }
    let full: Vec<_> = rows.iter().filter(|r| r.3).collect();
    if full.len() < 2 {
        bail!("the table never stayed full for two intervals; lower --capacity or run longer");
    }
    let (first, last) = (full[0], full[full.len() - 1]);
    let change = |a: f64, b: f64| (b - a) / a * 100.0;
    println!(
        "last vs first full interval: inserts {:+.1} %, samples {:+.1} %, RSS {:+.1} %",
        change(first.0, last.0),
        change(first.1, last.1),
        change(first.2, last.2)
    );
    let flat = [
        change(first.0, last.0),
        change(first.1, last.1),
        change(first.2, last.2),
    ]
    .iter()
    .all(|c| c.abs() <= 10.0);
    println!(
        "{}",
        if flat {
            "flat: every figure within 10 %"
        } else {
            "NOT flat: a figure moved more than 10 %"
        }
    );
    drop(server);
    if !flat {
        std::process::exit(1);
    }
    Ok(())
}
