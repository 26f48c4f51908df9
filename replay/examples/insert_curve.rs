//! How inserts grow with the number of actors: a real `replay serve` on a loopback port
//! (rate limiter off, KER at insert with the server's defaults) takes synthetic FetchPush
//! episodes from N concurrent actor connections, each its own TCP connection and Insert
//! stream keeping `--in-flight` episodes unacknowledged (1: an actor waits for each ack, as
//! an actor that makes an episode at a time does). For each N of `--actors`: real
//! transitions/s acknowledged, each episode's ack latency (send to ack) p50 and p99, and
//! the server's CPU seconds (user + system, from /proc) per real episode.
//!
//!     cargo build --release && cargo run --release --example insert_curve -- \
//!         [--actors 1,2,4,8,16,32,64,128,256] [--seconds 5] [--in-flight 1]
//!
//! One JSON object a line on stdout. The actors run in this process on the same two
//! cores as the server: the figures are the server's with its clients beside it. A
//! benchmark: run it with nothing else on the machine, and commit its output under
//! `results/bench/`.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use clap::Parser;
use ker_proto::v1 as pb;
use pb::replay_service_client::ReplayServiceClient;
use replay::synthetic;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

/// Steps of each synthetic episode (`synthetic::actor_pool`'s FetchPush episodes).
const STEPS: usize = 50;

mod common;
use common::Serve;

#[derive(Parser)]
#[command(about = "Insert throughput, ack latency and server CPU against concurrent actors")]
struct Args {
    /// The server binary to start.
    #[arg(long, default_value = "target/release/replay")]
    replay_bin: String,
    /// Concurrent actor connections to measure at.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "1,2,4,8,16,32,64,128,256"
    )]
    actors: Vec<usize>,
    /// Seconds measured at each count (after one second of warm-up).
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Unacknowledged episodes per connection.
    #[arg(long, default_value_t = 1)]
    in_flight: usize,
}

/// The server's CPU seconds so far (utime + stime of /proc/PID/stat).
fn cpu_seconds(pid: u32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let fields: Vec<f64> = rest
        .split_whitespace()
        .map(|f| f.parse().unwrap_or(0.0))
        .collect();
    // utime and stime are fields 14 and 15 of the line, 12 and 13 after the name.
    let ticks = fields.get(11).copied().unwrap_or(0.0) + fields.get(12).copied().unwrap_or(0.0);
    ticks / 100.0
}

/// Ack latencies recorded while `recording` is set.
#[derive(Default)]
struct Acks {
    latencies: Mutex<Vec<Duration>>,
    recording: AtomicBool,
}

/// One actor: streams episodes, `in_flight` unacknowledged, until `stop`.
async fn actor(
    addr: String,
    id: usize,
    in_flight: usize,
    acks: Arc<Acks>,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let mut client = ReplayServiceClient::connect(addr).await?;
    let pool = synthetic::actor_pool(&format!("insert-curve-{id}"), id as u64);
    let (tx, rx) = mpsc::channel(in_flight);
    let mut stream = client.insert(ReceiverStream::new(rx)).await?.into_inner();
    let mut sent_at = VecDeque::new();
    let mut sent = 0u64;
    let mut send = |sent_at: &mut VecDeque<Instant>| {
        sent += 1;
        sent_at.push_back(Instant::now());
        pb::Episode {
            sequence: sent,
            ..pool[sent as usize % pool.len()].clone()
        }
    };
    for _ in 0..in_flight {
        tx.send(send(&mut sent_at)).await?;
    }
    while let Some(ack) = stream.message().await? {
        if ack.error_code != 0 {
            bail!("episode refused: {}", ack.error);
        }
        let at = sent_at.pop_front().context("an ack for nothing sent")?;
        if acks.recording.load(Ordering::Relaxed) {
            acks.latencies.lock().expect("no panics").push(at.elapsed());
        }
        if stop.load(Ordering::Relaxed) {
            break;
        }
        tx.send(send(&mut sent_at)).await?;
    }
    Ok(())
}

fn quantile_ms(sorted: &[Duration], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i].as_secs_f64() * 1e3
}

#[tokio::main]
async fn main() -> Result<()> {
    let args = Args::parse();
    if args.actors.contains(&0) || args.in_flight == 0 || args.seconds <= 0.0 {
        bail!("--actors counts, --in-flight and --seconds must be positive");
    }
    let server = Serve::start(&args.replay_bin, &[]).await?;
    let (pid, addr) = (server.pid(), server.addr.clone());
    for &n in &args.actors {
        let acks = Arc::new(Acks::default());
        let stop = Arc::new(AtomicBool::new(false));
        let tasks: Vec<_> = (0..n)
            .map(|id| {
                tokio::spawn(actor(
                    addr.clone(),
                    id,
                    args.in_flight,
                    acks.clone(),
                    stop.clone(),
                ))
            })
            .collect();
        tokio::time::sleep(Duration::from_secs(1)).await;
        let cpu = cpu_seconds(pid);
        acks.recording.store(true, Ordering::Relaxed);
        let started = Instant::now();
        tokio::time::sleep(Duration::from_secs_f64(args.seconds)).await;
        acks.recording.store(false, Ordering::Relaxed);
        let elapsed = started.elapsed().as_secs_f64();
        let cpu = cpu_seconds(pid) - cpu;
        stop.store(true, Ordering::Relaxed);
        for t in tasks {
            t.await.context("an actor task")??;
        }
        let mut latencies = std::mem::take(&mut *acks.latencies.lock().expect("no panics"));
        latencies.sort();
        let episodes = latencies.len() as f64;
        println!(
            r#"{{"kind": "insert", "transport": "grpc", "actors": {n}, "in_flight": {}, "episodes_per_s": {:.1}, "real_transitions_per_s": {:.0}, "ack_p50_ms": {:.3}, "ack_p99_ms": {:.3}, "server_cpu_ms_per_episode": {:.3}, "server_cores_busy": {:.2}}}"#,
            args.in_flight,
            episodes / elapsed,
            episodes * STEPS as f64 / elapsed,
            quantile_ms(&latencies, 0.5),
            quantile_ms(&latencies, 0.99),
            cpu * 1e3 / episodes.max(1.0),
            cpu / elapsed,
        );
    }
    drop(server);
    Ok(())
}
