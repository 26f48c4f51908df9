//! One server process through the library calls `main` makes (`replay::run`), on port 0:
//! restored from its data directory, serving inserts, writing the interval checkpoint
//! while it runs and a last one at shutdown, and restored from those by the next process.

use std::path::{Path, PathBuf};
use std::time::Duration;

use ker_proto::v1 as pb;
use pb::replay_service_client::ReplayServiceClient;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::persistence;
use replay::rate_limiter::RateLimiterConfig;
use replay::run::{RunConfig, Server};
use replay::server::ReplayConfig;
use replay::service::MessageLimits;
use replay::synthetic;
use replay::task::TaskTable;
use replay::wal::SyncPolicy;
use tokio_util::sync::CancellationToken;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ker-run-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn config(dir: &Path, checkpoint_every: Option<Duration>) -> RunConfig {
    RunConfig {
        replay: ReplayConfig {
            rate_limit: RateLimiterConfig::off(),
            seed: Some(3),
            ..Default::default()
        },
        data_dir: Some(dir.to_owned()),
        wal_sync: SyncPolicy::Always,
        wal_sync_interval: Duration::from_millis(100),
        checkpoint_every,
        limits: MessageLimits::default(),
        access: Default::default(),
        shm: None,
        metrics: false,
    }
}

fn real_episodes(server: &Server) -> u64 {
    server
        .replay()
        .stats()
        .tables
        .iter()
        .map(|t| t.real_episodes)
        .sum()
}

/// Inserts `n` FetchPush episodes over one stream; the acks' count of stored ones.
async fn insert(addr: &str, n: u64) -> usize {
    let mut client = ReplayServiceClient::connect(addr.to_owned()).await.unwrap();
    let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
    let episodes: Vec<pb::Episode> = (0..n)
        .map(|i| {
            let mut e = synthetic::episode(task, 50, &mut SmallRng::seed_from_u64(i));
            (e.actor_id, e.sequence) = ("run-test".into(), i);
            e
        })
        .collect();
    let mut acks = client
        .insert(tokio_stream::iter(episodes))
        .await
        .unwrap()
        .into_inner();
    let mut stored = 0;
    while let Some(ack) = acks.message().await.unwrap() {
        stored += usize::from(ack.error_code == 0 && ack.episode_id != 0);
    }
    stored
}

/// Shuts a running server down and waits until it has stopped cleanly.
async fn stop(
    shutdown: CancellationToken,
    running: tokio::task::JoinHandle<Result<(), replay::run::RunError>>,
) {
    shutdown.cancel();
    tokio::time::timeout(Duration::from_secs(20), running)
        .await
        .expect("stops in time")
        .unwrap()
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_checkpoints_while_it_runs_and_at_shutdown_and_the_next_one_restores() {
    let dir = scratch("cycle");
    let server = Server::open(config(&dir, Some(Duration::from_millis(200)))).unwrap();
    assert_eq!(real_episodes(&server), 0);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = format!("http://{}", listener.local_addr().unwrap());
    let shutdown = CancellationToken::new();
    let running = tokio::spawn(server.run(listener, shutdown.clone()));

    assert_eq!(insert(&addr, 3).await, 3);
    // The interval checkpoint: one appears while the server runs.
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    while persistence::checkpoints(&dir).unwrap().is_empty() {
        assert!(
            tokio::time::Instant::now() < deadline,
            "no interval checkpoint"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert_eq!(insert(&addr, 2).await, 2);
    stop(shutdown, running).await;

    // The last checkpoint holds all five, with no log to replay after it.
    let (last_segment, last) = persistence::checkpoints(&dir).unwrap().pop().unwrap();
    let next = Server::open(config(&dir, None)).unwrap();
    assert_eq!(real_episodes(&next), 5);
    assert_eq!(
        persistence::checkpoints(&dir).unwrap().pop().unwrap(),
        (last_segment, last),
        "nothing logged after the last checkpoint, so the restore writes none"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[tokio::test]
async fn a_store_that_cannot_be_restored_is_refused_before_anything_listens() {
    let dir = scratch("refused");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(persistence::path(&dir, 1), b"not a checkpoint").unwrap();
    let err = Server::open(config(&dir, None)).err().expect("refused");
    assert!(err.to_string().contains("replay-0000000001.ckpt"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Streams FetchPush episodes into `addr` until the server ends the stream; the count the
/// acks say were stored.
async fn insert_until_stopped(addr: String, acked: tokio::sync::mpsc::UnboundedSender<()>) -> u64 {
    let mut client = ReplayServiceClient::connect(addr).await.unwrap();
    let (tx, rx) = tokio::sync::mpsc::channel(4);
    tokio::spawn(async move {
        let task = TaskTable::builtin().find("FetchPush-v4").unwrap();
        for i in 0.. {
            let mut e = synthetic::episode(task, 50, &mut SmallRng::seed_from_u64(i));
            (e.actor_id, e.sequence) = ("shutdown-test".into(), i);
            if tx.send(e).await.is_err() {
                break;
            }
        }
    });
    let episodes = tokio_stream::wrappers::ReceiverStream::new(rx);
    let mut acks = client.insert(episodes).await.unwrap().into_inner();
    let mut stored = 0;
    // A clean stop ends the stream with its status; a transport error here (a reset
    // connection) could have cost acks the server sent.
    while let Some(ack) = acks.message().await.expect("the stream ends cleanly") {
        assert_eq!(ack.error_code, 0, "{}", ack.error);
        stored += 1;
        let _ = acked.send(());
    }
    stored
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_shutdown_during_inserts_stores_exactly_the_episodes_it_acknowledged() {
    // Each insert spends most of its time in the log's fsync, where a shutdown would find
    // it; several rounds, each stopped after a different number of acks.
    for round in 0..6u64 {
        let dir = scratch(&format!("shutdown-{round}"));
        let server = Server::open(config(&dir, None)).unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = format!("http://{}", listener.local_addr().unwrap());
        let shutdown = CancellationToken::new();
        let running = tokio::spawn(server.run(listener, shutdown.clone()));
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let actor = tokio::spawn(insert_until_stopped(addr, tx));
        for _ in 0..3 + 2 * round {
            rx.recv().await.expect("acks come");
        }
        stop(shutdown, running).await;
        let acked = actor.await.unwrap();
        let next = Server::open(config(&dir, None)).unwrap();
        assert_eq!(
            real_episodes(&next),
            acked,
            "round {round}: the next server holds what was acknowledged, no more, no less"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
