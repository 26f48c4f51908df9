//! HER + GER 256-batches per second, in process and over loopback gRPC to 1 and to several
//! client processes: the replay server's side of `replay/bench/compare_sampling.py`, which
//! runs the anchors (numpy, cpprb) on the same data in the same run.
//!
//! `cargo bench --workspace --bench sample_rate -- [--seconds S] [--episodes N]
//! [--clients 1,4]` (`--clients ''`: in process only) prints one JSON object a line; under
//! `cargo test` it runs each path for a moment. The store: N synthetic 50-step FetchPush
//! episodes, each with its KER copies, the rate limiter off, seed 1. Each figure is
//! measured with GER at its default (4 jittered goals a transition: 1,280 rows a batch)
//! and off (256 rows).
//! - `in_process`: `Replay::sample`, as the service calls it, on one thread.
//! - `grpc`: the real `replay serve` binary, and clients that are processes of this bench
//!   (`--client ADDR`), each holding one `SampleStream` open and decoding and touching every
//!   batch (the rewards summed). The figure is the sum of the clients' rates over the same
//!   window, after a warm-up.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ker_proto::v1 as pb;
use pb::replay_service_client::ReplayServiceClient;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::sampler::SamplerConfig;
use replay::server::{Replay, ReplayConfig};
use replay::synthetic;
use replay::task::TaskTable;
use tokio::runtime::Runtime;
use tonic::transport::Channel;

const ENV: &str = "FetchPush-v4";
const BATCH: u32 = 256;
/// Seconds each client streams before its window opens, so that all are connected and the
/// server's buffers are warm.
const WARMUP_S: f64 = 1.0;

/// The name libtest's filters are matched against.
const NAME: &str = "sample_rate";

/// libtest's `FILTER`, `--skip`, `--exact` and `--list`, as `cargo test -- ...` passes them.
#[derive(Default)]
struct Selection {
    filters: Vec<String>,
    skips: Vec<String>,
    exact: bool,
    list: bool,
}

impl Selection {
    fn selects(&self, name: &str) -> bool {
        let hit = |f: &String| {
            if self.exact {
                f == name
            } else {
                name.contains(f.as_str())
            }
        };
        (self.filters.is_empty() || self.filters.iter().any(hit)) && !self.skips.iter().any(hit)
    }
}

struct Options {
    seconds: f64,
    episodes: usize,
    clients: Vec<usize>,
    /// This process is a client of the server at this address.
    client: Option<String>,
    /// Under `cargo test`, libtest's selection: the bench is one test named `sample_rate`.
    selection: Selection,
}

fn options() -> Options {
    // `cargo bench` passes --bench; under `cargo test` this is a smoke test of every path.
    let testing = !std::env::args().any(|a| a == "--bench");
    let mut o = if !testing {
        Options {
            seconds: 5.0,
            episodes: 1000,
            clients: vec![1, 4],
            client: None,
            selection: Selection::default(),
        }
    } else {
        Options {
            seconds: 0.2,
            episodes: 20,
            clients: vec![2],
            client: None,
            selection: Selection::default(),
        }
    };
    let mut args = std::env::args().skip(1);
    while let Some(arg) = args.next() {
        let mut value = || {
            args.next()
                .unwrap_or_else(|| usage(&format!("{arg} needs a value")))
        };
        match arg.as_str() {
            "--seconds" => o.seconds = parse(&arg, &value()),
            "--episodes" => o.episodes = parse(&arg, &value()),
            "--clients" => {
                o.clients = value()
                    .split(',')
                    .filter(|n| !n.is_empty())
                    .map(|n| parse(&arg, n))
                    .collect()
            }
            "--client" => o.client = Some(value()),
            "--bench" => {}
            // `cargo test -- FILTER --nocapture`: libtest's filters and flags.
            "--skip" if testing => o.selection.skips.push(value()),
            "--exact" if testing => o.selection.exact = true,
            "--list" if testing => o.selection.list = true,
            "--test-threads" | "--color" | "--format" | "--logfile" | "--shuffle-seed" | "-Z"
                if testing =>
            {
                value();
            }
            filter if testing && !filter.starts_with('-') => {
                o.selection.filters.push(filter.into())
            }
            _ if testing => {}
            other => usage(&format!("unknown argument {other}")),
        }
    }
    o
}

fn parse<T: std::str::FromStr>(flag: &str, value: &str) -> T {
    value
        .parse()
        .unwrap_or_else(|_| usage(&format!("{flag}: cannot read {value:?}")))
}

fn usage(problem: &str) -> ! {
    eprintln!(
        "sample_rate: {problem}\nusage: cargo bench --workspace --bench sample_rate -- \
         [--seconds S] [--episodes N] [--clients 1,4]"
    );
    std::process::exit(2)
}

fn episodes(n: usize) -> Vec<pb::Episode> {
    let task = TaskTable::builtin()
        .find(ENV)
        .expect("FetchPush is built in");
    let mut rng = SmallRng::seed_from_u64(2);
    (0..n)
        .map(|_| synthetic::episode(task, 50, &mut rng))
        .collect()
}

fn touch(batch: &pb::Batch) -> f32 {
    batch
        .rewards
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes(b.try_into().expect("4 bytes")))
        .sum()
}

fn request() -> pb::SampleRequest {
    pb::SampleRequest {
        env_id: ENV.into(),
        batch_size: BATCH,
        ..Default::default()
    }
}

fn in_process(rt: &Runtime, o: &Options, ger_copies: usize) -> f64 {
    let replay = Replay::new(ReplayConfig {
        sampler: SamplerConfig {
            ger_copies,
            ..Default::default()
        },
        ..synthetic::bench_config()
    })
    .expect("a valid configuration");
    rt.block_on(async {
        for e in episodes(o.episodes) {
            replay.insert(e).await;
        }
        let req = request();
        let mut touched = 0.0;
        let started = Instant::now();
        let mut n = 0u64;
        while started.elapsed().as_secs_f64() < o.seconds {
            touched += touch(&replay.sample(&req).await.expect("a batch"));
            n += 1;
        }
        std::hint::black_box(touched);
        n as f64 / started.elapsed().as_secs_f64()
    })
}

/// A `replay serve` on a free loopback port, killed on drop.
struct Server {
    child: Child,
    address: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn server(rt: &Runtime, o: &Options, ger_copies: usize) -> Server {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let listen = format!("127.0.0.1:{port}");
    let child = Command::new(env!("CARGO_BIN_EXE_replay"))
        .args(["serve", "--listen", &listen, "--seed", "1"])
        .args(["--samples-per-insert", "0", "--min-size", "1"])
        .args(["--ker-workspace-check", "false"])
        .args(["--ger-copies", &ger_copies.to_string()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("target/release/replay starts");
    let server = Server {
        child,
        address: format!("http://{listen}"),
    };
    rt.block_on(async {
        let mut client = connect(&server.address, Duration::from_secs(30)).await;
        let stream = tokio_stream::iter(episodes(o.episodes));
        let mut acks = client
            .insert(stream)
            .await
            .expect("Insert is answered")
            .into_inner();
        let mut stored = 0;
        while let Some(ack) = acks.message().await.expect("acks") {
            assert_eq!(
                ack.error_code, 0,
                "the server refused a synthetic episode: {ack:?}"
            );
            stored += 1;
        }
        assert_eq!(stored, o.episodes);
    });
    server
}

async fn connect(address: &str, within: Duration) -> ReplayServiceClient<Channel> {
    let deadline = Instant::now() + within;
    loop {
        match ReplayServiceClient::connect(address.to_string()).await {
            Ok(c) => return c.max_decoding_message_size(64 << 20),
            Err(e) if Instant::now() > deadline => panic!("{address} did not answer: {e}"),
            Err(_) => tokio::time::sleep(Duration::from_millis(50)).await,
        }
    }
}

/// The client process: streams for the warm-up and `seconds`, prints its rate.
fn client(rt: &Runtime, address: &str, seconds: f64) {
    let rate = rt.block_on(async {
        let mut client = connect(address, Duration::from_secs(10)).await;
        let mut stream = client
            .sample_stream(pb::SampleStreamRequest {
                request: Some(request()),
                count: 0,
            })
            .await
            .expect("SampleStream is answered")
            .into_inner();
        let mut touched = 0.0;
        let started = Instant::now();
        let mut window: Option<(Instant, u64)> = None;
        loop {
            let batch = stream.message().await.expect("a batch").expect("no end");
            touched += touch(&batch);
            let elapsed = started.elapsed().as_secs_f64();
            match &mut window {
                None if elapsed >= WARMUP_S => window = Some((Instant::now(), 0)),
                None => {}
                Some((from, n)) => {
                    *n += 1;
                    if from.elapsed().as_secs_f64() >= seconds {
                        std::hint::black_box(touched);
                        break *n as f64 / from.elapsed().as_secs_f64();
                    }
                }
            }
        }
    });
    println!("{rate}");
}

fn grpc(rt: &Runtime, o: &Options, ger_copies: usize, clients: usize) -> Vec<f64> {
    let server = server(rt, o, ger_copies);
    let exe = std::env::current_exe().expect("this bench's path");
    let children: Vec<Child> = (0..clients)
        .map(|_| {
            Command::new(&exe)
                .args(["--client", &server.address])
                .args(["--seconds", &o.seconds.to_string()])
                .stdout(Stdio::piped())
                .spawn()
                .expect("a client process")
        })
        .collect();
    children
        .into_iter()
        .map(|mut c| {
            let mut line = String::new();
            BufReader::new(c.stdout.take().expect("piped"))
                .read_line(&mut line)
                .expect("the client's rate");
            assert!(c.wait().expect("the client exits").success());
            line.trim().parse().expect("a rate")
        })
        .collect()
}

fn main() {
    let o = options();
    if o.selection.list {
        println!("{NAME}: test");
        return;
    }
    if !o.selection.selects(NAME) {
        println!("{NAME}: not selected by the filter");
        return;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .expect("a runtime");
    if let Some(address) = &o.client {
        return client(&rt, address, o.seconds);
    }
    for ger_copies in [4, 0] {
        let rows = BATCH as usize * (1 + ger_copies);
        let rate = in_process(&rt, &o, ger_copies);
        println!(
            r#"{{"impl": "ker-replay", "where": "in_process", "clients": 1, "rows": {rows}, "batches_per_s": {rate:.1}}}"#
        );
        for &n in &o.clients {
            let rates = grpc(&rt, &o, ger_copies, n);
            let total: f64 = rates.iter().sum();
            println!(
                r#"{{"impl": "ker-replay", "where": "grpc", "clients": {n}, "rows": {rows}, "batches_per_s": {total:.1}, "per_client": {rates:?}}}"#
            );
        }
    }
}
