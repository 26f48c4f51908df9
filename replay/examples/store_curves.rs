//! How the replay store's costs grow with its size: for each size, in a process of its own
//! (so that each resident-memory figure is that size's alone), a FetchPush table is filled
//! with synthetic 50-step episodes and measured: resident bytes per stored transition
//! against the raw float bytes of one (observation, achieved goal, action, goal), the
//! insert time per real episode, and sampling of 256-batches, HER + GER (1,280 rows) and
//! HER alone, as batches/s and each batch's latency p50 and p99: in process, and over one
//! SampleStream from the real gRPC service on loopback (a client in the same process,
//! decoding every batch; its latency is the time between two batches, and the batches
//! arrive in bursts, so the stream's lines also give the median batches between two gaps
//! over `GAP` and the share of the stream's time spent in such gaps). `--stream-window`
//! sets the client's HTTP/2 stream window, which bounds how far the server runs ahead.
//!
//! Each size is measured twice: KER at insert (the size is the stored transitions, 16
//! trajectories per real episode) and KER at sample over the same real episodes (only
//! those stored, one transform drawn per sampled transition).
//!
//!     cargo run --release --example store_curves -- [--sizes 1e4,1e5,1e6,1e7] [--seconds 3]
//!         [--stream-window BYTES]
//!
//! One JSON object a line on stdout; progress on stderr. A benchmark: run it with nothing
//! else on the machine, and commit its output under `results/bench/`.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ker_proto::v1 as pb;
use ker_runtime::access::ServerAccess;
use pb::replay_service_client::ReplayServiceClient;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::kaleidoscope::KerConfig;
use replay::sampler::SamplerConfig;
use replay::server::{Replay, ReplayConfig};
use replay::service::{self, MessageLimits};
use replay::synthetic;
use replay::task::TaskTable;

const ENV: &str = "FetchPush-v4";
const STEPS: usize = 50;
const BATCH: u32 = 256;
/// A wait between two streamed batches counted as a gap between bursts: many times the
/// time a client takes to decode one batch, and still far below a learner's update.
const GAP: Duration = Duration::from_micros(300);

#[derive(Debug, Clone, Copy, PartialEq)]
enum KerAt {
    Insert,
    Sample,
}

impl KerAt {
    fn name(self) -> &'static str {
        match self {
            KerAt::Insert => "insert",
            KerAt::Sample => "sample",
        }
    }
}

/// How the replay store's costs grow with its size (docs/benchmarks.md).
#[derive(clap::Parser)]
struct Options {
    /// Stored transitions to measure at, KER's copies included (1e4, 250000, ...).
    #[arg(long, value_delimiter = ',', value_parser = count, default_value = "1e4,1e5,1e6,1e7")]
    sizes: Vec<u64>,
    /// Seconds of sampling for each figure.
    #[arg(long, default_value_t = 3.0, value_parser = positive)]
    seconds: f64,
    /// The stream client's HTTP/2 stream window in bytes (its connection window twice
    /// that); unset, tonic's default.
    #[arg(long, value_parser = clap::value_parser!(u32).range(65_535..=1 << 30))]
    stream_window: Option<u32>,
    /// Measure one size in this process, SIZE:insert or SIZE:sample (what the parent runs
    /// each child with).
    #[arg(long, value_parser = one, hide = true)]
    one: Option<(u64, KerAt)>,
}

/// A count such as 1e6, 3e5 or 250000, from 1 to 1e9.
fn count(text: &str) -> Result<u64, String> {
    let value: f64 = text.parse().map_err(|_| format!("cannot read {text:?}"))?;
    if !(1.0..=1e9).contains(&value) {
        return Err(format!("{text} is outside 1 ..= 1e9"));
    }
    Ok(value as u64)
}

fn positive(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s > 0.0 => Ok(s),
        _ => Err(format!("{text:?} is not a positive number of seconds")),
    }
}

fn one(text: &str) -> Result<(u64, KerAt), String> {
    let (size, at) = text.split_once(':').ok_or("SIZE:insert or SIZE:sample")?;
    let at = match at {
        "insert" => KerAt::Insert,
        "sample" => KerAt::Sample,
        _ => return Err(format!("{at:?} is neither insert nor sample")),
    };
    Ok((count(size)?, at))
}

/// This process's resident set, in bytes (Linux's /proc/self/statm).
fn resident_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").expect("/proc/self/statm");
    let pages: u64 = statm
        .split_whitespace()
        .nth(1)
        .and_then(|p| p.parse().ok())
        .expect("statm's resident pages");
    pages * 4096
}

/// The p-th quantile (0 ..= 1) of sorted durations, in microseconds.
fn quantile_us(sorted: &[Duration], p: f64) -> f64 {
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i].as_secs_f64() * 1e6
}

/// Samples 256-batches for `seconds`: batches/s, p50 and p99 of a batch's latency (µs).
async fn sampling(replay: &Replay, seconds: f64) -> (f64, f64, f64) {
    let request = pb::SampleRequest {
        env_id: ENV.into(),
        batch_size: BATCH,
        ..Default::default()
    };
    let mut times = Vec::new();
    let started = Instant::now();
    while started.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        std::hint::black_box(replay.sample(&request).await.expect("a batch"));
        times.push(t.elapsed());
    }
    let rate = times.len() as f64 / started.elapsed().as_secs_f64();
    times.sort();
    (rate, quantile_us(&times, 0.5), quantile_us(&times, 0.99))
}

/// How a stream's batches bunch: the median count of batches between two gaps longer than
/// `GAP`, and the share of the time spent in those gaps.
fn bursts(between: &[Duration]) -> (f64, f64) {
    let gaps: Vec<usize> = (0..between.len()).filter(|&i| between[i] > GAP).collect();
    let mut runs: Vec<usize> = gaps.windows(2).map(|w| w[1] - w[0]).collect();
    runs.sort_unstable();
    let median = runs
        .get(runs.len() / 2)
        .map_or(between.len() as f64, |&r| r as f64);
    let total: Duration = between.iter().sum();
    let waiting: Duration = gaps.iter().map(|&i| between[i]).sum();
    (median, waiting.as_secs_f64() / total.as_secs_f64())
}

/// Samples 256-batches over one SampleStream from the gRPC service serving `replay` on a
/// loopback port, for `seconds`: batches/s, p50 and p99 of the time between two batches
/// (µs), every batch decoded, its `bursts`, and the encoded bytes of its first batch.
async fn streamed(
    replay: Arc<Replay>,
    seconds: f64,
    window: Option<u32>,
) -> (f64, f64, f64, (f64, f64), usize) {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("a loopback port");
    let addr = listener.local_addr().expect("its address");
    let stop = tokio_util::sync::CancellationToken::new();
    let done = stop.clone();
    let server = tokio::spawn(service::serve(
        replay,
        listener,
        MessageLimits::default(),
        ServerAccess::default(),
        async move { done.cancelled().await },
    ));
    let channel = tonic::transport::Endpoint::from_shared(format!("http://{addr}"))
        .expect("a loopback address")
        .initial_stream_window_size(window)
        .initial_connection_window_size(window.map(|w| w.saturating_mul(2)))
        .connect()
        .await
        .expect("the service answers");
    let mut client = ReplayServiceClient::new(channel).max_decoding_message_size(64 << 20);
    let request = pb::SampleRequest {
        env_id: ENV.into(),
        batch_size: BATCH,
        ..Default::default()
    };
    let mut stream = client
        .sample_stream(pb::SampleStreamRequest {
            request: Some(request),
            count: 0,
        })
        .await
        .expect("a stream")
        .into_inner();
    let mut times = Vec::new();
    let mut bytes = 0;
    let started = Instant::now();
    let mut last = Instant::now();
    while started.elapsed().as_secs_f64() < seconds {
        let batch = stream.message().await.expect("a batch").expect("no end");
        if times.is_empty() {
            bytes = prost::Message::encoded_len(&batch);
        }
        std::hint::black_box(batch);
        times.push(last.elapsed());
        last = Instant::now();
    }
    let rate = times.len() as f64 / started.elapsed().as_secs_f64();
    drop(stream);
    stop.cancel();
    let _ = server.await;
    let bunching = bursts(&times);
    times.sort();
    (
        rate,
        quantile_us(&times, 0.5),
        quantile_us(&times, 0.99),
        bunching,
        bytes,
    )
}

/// One size in this process: fill, measure, print one JSON line.
fn measure(size: u64, at: KerAt, seconds: f64, window: Option<u32>) {
    let task = TaskTable::builtin()
        .find(ENV)
        .expect("FetchPush is built in");
    // The benchmarks' server: every synthetic copy kept, nothing waiting, a fixed seed.
    let base = synthetic::bench_config();
    let ker = base.ker;
    let per_episode = (STEPS * ker.trajectories()) as u64;
    // The real episodes that fill `size` stored transitions with KER at insert; at sample
    // the same real episodes, stored alone.
    let real = size.div_ceil(per_episode);
    let capacity = match at {
        KerAt::Insert => size,
        KerAt::Sample => real * STEPS as u64,
    };
    let mut sampled = Vec::new();
    for ger_copies in [4u32, 0] {
        let stored_ker = match at {
            KerAt::Insert => ker,
            KerAt::Sample => KerConfig {
                reflections: 0,
                mirror: false,
                ..ker
            },
        };
        let config = ReplayConfig {
            capacity,
            max_episode_steps: STEPS,
            ker: stored_ker,
            sampler: SamplerConfig {
                ger_copies: ger_copies as usize,
                ker: (at == KerAt::Sample).then_some(ker),
                ..Default::default()
            },
            ..base.clone()
        };
        // Two workers: the service and its client share the machine's two cores, as a
        // server and a learner on one host do; the in-process figures use one.
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .enable_all()
            .build()
            .expect("a runtime");
        let before = resident_bytes();
        let replay = Replay::new(config).unwrap_or_else(|e| {
            eprintln!("store_curves: size {size}: {e}");
            std::process::exit(2)
        });
        let mut rng = SmallRng::seed_from_u64(3);
        let filled = Instant::now();
        rt.block_on(async {
            for _ in 0..real {
                replay
                    .insert(synthetic::episode(task, STEPS, &mut rng))
                    .await;
            }
        });
        let insert_us = filled.elapsed().as_secs_f64() * 1e6 / real as f64;
        let resident = resident_bytes().saturating_sub(before);
        let t = replay.stats().tables.into_iter().next().expect("one table");
        let stored = t.real_transitions + t.augmented_transitions;
        let (rate, p50, p99) = rt.block_on(sampling(&replay, seconds));
        sampled.push(("in_process", ger_copies, rate, p50, p99, String::new()));
        let replay = Arc::new(replay);
        let (rate, p50, p99, (burst, share), bytes) =
            rt.block_on(streamed(replay.clone(), seconds, window));
        let bunching = format!(
            r#", "batch_bytes": {bytes}, "batches_between_gaps": {burst:.0}, "time_in_gaps": {share:.2}, "stream_window": {}"#,
            window.map_or("null".into(), |w| w.to_string())
        );
        sampled.push(("grpc_stream", ger_copies, rate, p50, p99, bunching));
        if ger_copies == 4 {
            let raw = (task.obs_dim + 2 * task.goal_dim + task.action_dim) as u64 * 4;
            println!(
                r#"{{"kind": "store", "ker_at": "{}", "size": {size}, "real_episodes": {real}, "stored_transitions": {stored}, "resident_bytes": {resident}, "bytes_per_stored_transition": {:.1}, "raw_bytes_per_transition": {raw}, "ratio_to_raw": {:.2}, "table_memory_bytes": {}, "insert_us_per_real_episode": {insert_us:.1}}}"#,
                at.name(),
                resident as f64 / stored as f64,
                resident as f64 / (stored * raw) as f64,
                t.memory_bytes,
            );
        }
    }
    for (path, ger_copies, rate, p50, p99, bunching) in sampled {
        let rows = BATCH as usize * (1 + ger_copies as usize);
        println!(
            r#"{{"kind": "sampling", "path": "{path}", "ker_at": "{}", "size": {size}, "rows": {rows}, "batches_per_s": {rate:.1}, "p50_us": {p50:.1}, "p99_us": {p99:.1}{bunching}}}"#,
            at.name()
        );
    }
}

fn main() {
    let o = <Options as clap::Parser>::parse();
    if let Some((size, at)) = o.one {
        return measure(size, at, o.seconds, o.stream_window);
    }
    let exe = std::env::current_exe().expect("this example's path");
    for &size in &o.sizes {
        for at in [KerAt::Insert, KerAt::Sample] {
            eprintln!(
                "store_curves: {size} stored transitions, KER at {}",
                at.name()
            );
            let mut child = Command::new(&exe)
                .args(["--one", &format!("{size}:{}", at.name())])
                .args(["--seconds", &o.seconds.to_string()])
                .args(
                    o.stream_window
                        .map(|w| vec!["--stream-window".to_string(), w.to_string()])
                        .unwrap_or_default(),
                )
                .stdout(Stdio::piped())
                .spawn()
                .expect("a child process");
            for line in BufReader::new(child.stdout.take().expect("piped")).lines() {
                println!("{}", line.expect("the child's output"));
            }
            if !child.wait().is_ok_and(|status| status.success()) {
                eprintln!(
                    "store_curves: the measurement of {size} (KER at {}) failed",
                    at.name()
                );
                std::process::exit(1);
            }
        }
    }
}
