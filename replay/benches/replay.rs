//! Insert with KER and sample with HER + GER, in process and over loopback gRPC.
//!
//! `cargo bench --workspace --bench replay`. Throughput is reported in real transitions per
//! second for inserts (each stored with 15 KER copies) and in 256-batches per second for
//! samples (each with 4 GER goals per transition, 1,280 training rows). `insert_wal` is the
//! cost of the write-ahead log under each `--wal-sync` policy, 16 inserts at a time (as from
//! 16 actors), on the disk that holds `target/`.

use std::sync::Arc;
use std::time::Duration;

use criterion::{BatchSize, Criterion, Throughput, criterion_group, criterion_main};
use ker_proto::v1 as pb;
use pb::replay_service_client::ReplayServiceClient;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::server::{Replay, ReplayConfig};
use replay::service::{MessageLimits, serve};
use replay::synthetic;
use replay::task::TaskTable;
use replay::wal::{SyncPolicy, Wal};
use tokio::runtime::Runtime;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::transport::Channel;

const ENV: &str = "FetchPush-v4";
/// Episodes per measured insert iteration over gRPC (one stream, all acks awaited).
const INSERT_CHUNK: usize = 64;
/// Batches per measured SampleStream iteration.
const STREAM_CHUNK: u64 = 64;

fn config() -> ReplayConfig {
    synthetic::bench_config()
}

fn episodes(n: usize) -> Vec<pb::Episode> {
    let task = TaskTable::builtin().find(ENV).unwrap();
    let mut rng = SmallRng::seed_from_u64(2);
    (0..n)
        .map(|_| synthetic::episode(task, 50, &mut rng))
        .collect()
}

/// A server on a loopback port with `fill` real episodes stored, and a client.
fn start(rt: &Runtime, fill: usize) -> (Arc<Replay>, ReplayServiceClient<Channel>) {
    rt.block_on(async {
        let replay = Arc::new(Replay::new(config()).unwrap());
        for e in episodes(fill) {
            replay.insert(e).await;
        }
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = format!("http://{}", listener.local_addr().unwrap());
        tokio::spawn(serve(
            Arc::clone(&replay),
            listener,
            MessageLimits::default(),
            Default::default(),
            std::future::pending(),
        ));
        let client = ReplayServiceClient::connect(addr)
            .await
            .unwrap()
            .max_decoding_message_size(64 << 20);
        (replay, client)
    })
}

fn insert(c: &mut Criterion) {
    let rt = Runtime::new().unwrap();
    let (replay, client) = start(&rt, 0);
    let pool = episodes(256);
    let mut g = c.benchmark_group("insert_ker16");
    g.throughput(Throughput::Elements(50));
    let mut i = 0;
    g.bench_function("in_process", |b| {
        b.to_async(&rt).iter_batched(
            || {
                i += 1;
                pool[i % pool.len()].clone()
            },
            |e| {
                let replay = Arc::clone(&replay);
                async move { replay.insert(e).await }
            },
            BatchSize::SmallInput,
        )
    });
    g.throughput(Throughput::Elements(50 * INSERT_CHUNK as u64));
    g.bench_function("grpc_stream", |b| {
        b.to_async(&rt).iter_batched(
            || pool[..INSERT_CHUNK].to_vec(),
            |chunk| {
                let mut client = client.clone();
                async move {
                    let (tx, rx) = mpsc::channel(INSERT_CHUNK);
                    for e in chunk {
                        tx.send(e).await.unwrap();
                    }
                    drop(tx);
                    let mut acks = client
                        .insert(ReceiverStream::new(rx))
                        .await
                        .unwrap()
                        .into_inner();
                    let mut n = 0;
                    while acks.message().await.unwrap().is_some() {
                        n += 1;
                    }
                    assert_eq!(n, INSERT_CHUNK);
                }
            },
            BatchSize::SmallInput,
        )
    });
    g.finish();
}

fn insert_wal(c: &mut Criterion) {
    const CONCURRENT: usize = 16;
    let rt = Runtime::new().unwrap();
    let pool = Arc::new(episodes(CONCURRENT));
    let mut g = c.benchmark_group("insert_wal");
    g.throughput(Throughput::Elements(50 * CONCURRENT as u64));
    for policy in [
        None,
        Some(SyncPolicy::Never),
        Some(SyncPolicy::Interval),
        Some(SyncPolicy::Always),
    ] {
        let replay = Arc::new(Replay::new(config()).unwrap());
        let dir =
            std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("bench-wal-{policy:?}"));
        let _ = std::fs::remove_dir_all(&dir);
        let wal = policy.map(|p| Arc::new(Wal::open(&dir, p, 1).unwrap()));
        if let Some(wal) = &wal {
            if wal.policy() == SyncPolicy::Interval {
                wal.spawn_syncer(
                    Duration::from_millis(100),
                    tokio_util::sync::CancellationToken::new(),
                );
            }
            replay.log_to(Arc::clone(wal));
        }
        let name = policy.map_or("off".to_owned(), |p| format!("{p:?}").to_lowercase());
        let mut rounds = 0u64;
        g.bench_function(name, |b| {
            b.to_async(&rt).iter_batched(
                || {
                    // Keep the log short, as checkpoints do.
                    rounds += 1;
                    if let Some(wal) = wal.as_ref().filter(|_| rounds.is_multiple_of(64)) {
                        let old = wal.rotate().unwrap();
                        wal.remove_before(old + 1).unwrap();
                    }
                },
                |()| {
                    let (replay, pool) = (Arc::clone(&replay), Arc::clone(&pool));
                    async move {
                        let tasks: Vec<_> = (0..CONCURRENT)
                            .map(|i| {
                                let (replay, e) = (Arc::clone(&replay), pool[i].clone());
                                tokio::spawn(async move { replay.insert(e).await })
                            })
                            .collect();
                        for t in tasks {
                            assert_eq!(t.await.unwrap().error_code, 0);
                        }
                    }
                },
                BatchSize::SmallInput,
            )
        });
        let _ = std::fs::remove_dir_all(&dir);
    }
    g.finish();
}

fn sample(c: &mut Criterion) {
    let rt = Runtime::new().unwrap();
    // 1,000 real episodes × 16 trajectories × 50 steps = 800,000 stored transitions.
    let (replay, client) = start(&rt, 1000);
    let request = pb::SampleRequest {
        env_id: ENV.into(),
        batch_size: 256,
        ..Default::default()
    };
    let mut g = c.benchmark_group("sample_256_her_ger");
    g.throughput(Throughput::Elements(1));
    g.bench_function("in_process", |b| {
        b.to_async(&rt).iter(|| {
            let replay = Arc::clone(&replay);
            let request = request.clone();
            async move { replay.sample(&request).await.unwrap() }
        })
    });
    let env = TaskTable::builtin().find(ENV).unwrap();
    let table = replay::table::Table::new(1_000_000, env, 1000, Default::default());
    let mut rng = SmallRng::seed_from_u64(3);
    for e in episodes(1000) {
        let data = replay::episode::validate(e, TaskTable::builtin(), 1000)
            .unwrap()
            .data;
        let copies =
            replay::kaleidoscope::augment(env.ker.as_ref(), &config().ker, &data, &mut rng).copies;
        table.insert(data, copies);
    }
    g.bench_function("draw_and_build", |b| {
        b.iter(|| {
            replay::sampler::build_batch(env, &config().sampler, &table, 256, &mut rng).unwrap()
        })
    });
    g.bench_function("grpc_unary", |b| {
        b.to_async(&rt).iter(|| {
            let mut client = client.clone();
            let request = request.clone();
            async move { client.sample(request).await.unwrap() }
        })
    });
    g.throughput(Throughput::Elements(STREAM_CHUNK));
    g.bench_function("grpc_stream", |b| {
        b.to_async(&rt).iter(|| {
            let mut client = client.clone();
            let request = request.clone();
            async move {
                let req = pb::SampleStreamRequest {
                    request: Some(request),
                    count: STREAM_CHUNK,
                };
                let mut s = client.sample_stream(req).await.unwrap().into_inner();
                while s.message().await.unwrap().is_some() {}
            }
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(5)).warm_up_time(Duration::from_secs(1));
    targets = insert, insert_wal, sample
}
criterion_main!(benches);
