//! A real tonic server on port 0: insert → sample → stats → read-back, bad input, health,
//! reflection and graceful shutdown.

use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::time::Duration;

use ker_proto::floats::{edit, from_bytes, to_bytes};
use ker_proto::v1 as pb;
use pb::replay_service_client::ReplayServiceClient;
use rand::SeedableRng;
use rand::rngs::SmallRng;
use replay::admin;
use replay::rate_limiter::RateLimiterConfig;
use replay::server::{Replay, ReplayConfig};
use replay::service::{MessageLimits, serve};
use replay::synthetic;
use replay::task::TaskTable;
use tokio::sync::{mpsc, oneshot};
use tokio::task::JoinHandle;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;

struct TestServer {
    addr: String,
    stop: Option<oneshot::Sender<()>>,
    handle: JoinHandle<Result<(), ker_runtime::access::ServeError>>,
}

impl TestServer {
    async fn start(config: ReplayConfig) -> Self {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = format!("http://{}", listener.local_addr().unwrap());
        let (stop, stopped) = oneshot::channel::<()>();
        let replay = Arc::new(Replay::new(config).unwrap());
        let handle = tokio::spawn(serve(
            replay,
            listener,
            MessageLimits::default(),
            Default::default(),
            async move {
                let _ = stopped.await;
            },
        ));
        Self {
            addr,
            stop: Some(stop),
            handle,
        }
    }

    async fn client(&self) -> ReplayServiceClient<Channel> {
        ReplayServiceClient::connect(self.addr.clone())
            .await
            .unwrap()
            .max_decoding_message_size(64 << 20)
    }

    async fn stop(mut self) {
        self.stop.take().unwrap().send(()).unwrap();
        tokio::time::timeout(Duration::from_secs(5), self.handle)
            .await
            .expect("stops in time")
            .unwrap()
            .unwrap();
    }
}

/// No ratio, sampling from the first episode: the tests drive the limiter themselves.
fn free_config() -> ReplayConfig {
    ReplayConfig {
        rate_limit: RateLimiterConfig::off(),
        seed: Some(7),
        ..Default::default()
    }
}

fn push_episode(seed: u64) -> pb::Episode {
    let mut e = synthetic::episode(
        TaskTable::builtin().find("FetchPush-v4").unwrap(),
        50,
        &mut SmallRng::seed_from_u64(seed),
    );
    e.actor_id = "a1".into();
    e.sequence = seed;
    e
}

/// Sends `episodes` over one Insert stream and returns the acks.
async fn insert_all(
    client: &mut ReplayServiceClient<Channel>,
    episodes: Vec<pb::Episode>,
) -> Vec<pb::InsertAck> {
    let n = episodes.len();
    let (tx, rx) = mpsc::channel(n.max(1));
    for e in episodes {
        tx.send(e).await.unwrap();
    }
    drop(tx);
    let mut acks = client
        .insert(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    let mut out = vec![];
    while let Some(ack) = acks.message().await.unwrap() {
        out.push(ack);
    }
    assert_eq!(out.len(), n, "one ack per episode");
    out
}

async fn table_stats(client: &mut ReplayServiceClient<Channel>) -> pb::StatsResponse {
    client
        .stats(pb::StatsRequest {})
        .await
        .unwrap()
        .into_inner()
}

#[tokio::test]
async fn insert_sample_stats_and_read_back() {
    let server = TestServer::start(free_config()).await;
    let mut client = server.client().await;
    let sent: Vec<pb::Episode> = (1..=3).map(push_episode).collect();
    let acks = insert_all(&mut client, sent.clone()).await;
    for (ack, ep) in acks.iter().zip(&sent) {
        assert_eq!(
            (ack.sequence, ack.error_code, ack.error.as_str()),
            (ep.sequence, 0, "")
        );
        assert!(ack.episode_id > 0);
        assert_eq!(ack.copies_stored + ack.copies_rejected, 16);
    }
    let stored: u64 = acks.iter().map(|a| a.copies_stored as u64).sum();

    let batch = client
        .sample(pb::SampleRequest {
            env_id: "FetchPush-v4".into(),
            batch_size: 64,
            ..Default::default()
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((batch.size, batch.goal_copies, batch.obs_dim), (64, 5, 25));
    let floats = |b: &[u8]| ker_proto::floats::from_bytes("test", b).unwrap().len();
    assert_eq!(floats(&batch.observations), 64 * 25);
    assert_eq!(floats(&batch.next_observations), 64 * 25);
    assert_eq!(floats(&batch.next_achieved_goals), 64 * 3);
    assert_eq!(floats(&batch.actions), 64 * 4);
    assert_eq!(floats(&batch.goals), 5 * 64 * 3);
    assert_eq!(floats(&batch.rewards), 5 * 64);
    assert_eq!(
        (
            batch.episode_ids.len(),
            batch.steps.len(),
            batch.her_relabelled.len()
        ),
        (64, 64, 64)
    );
    // An empty env_id names the only table.
    let default_batch = client
        .sample(pb::SampleRequest::default())
        .await
        .unwrap()
        .into_inner();
    assert_eq!(default_batch.size, 256);

    let stats = table_stats(&mut client).await;
    assert_eq!(stats.tables.len(), 1);
    let t = &stats.tables[0];
    assert_eq!(t.env_id, "FetchPush-v4");
    assert_eq!((t.real_episodes, t.real_transitions), (3, 150));
    assert_eq!(t.augmented_episodes, stored - 3);
    assert_eq!(t.augmented_transitions, (stored - 3) * 50);
    assert_eq!(t.copies_rejected, 48 - stored);
    assert_eq!(
        (t.inserted_real_episodes, t.inserted_real_transitions),
        (3, 150)
    );
    assert_eq!((t.sampled_batches, t.sampled_transitions), (2, 64 + 256));
    assert!((t.samples_per_insert - 320.0 / 150.0).abs() < 1e-9);
    assert_eq!(t.actors.len(), 1);
    assert_eq!(
        (
            t.actors[0].actor_id.as_str(),
            t.actors[0].episodes,
            t.actors[0].transitions
        ),
        ("a1", 3, 150)
    );
    assert_eq!(t.recent_train_episodes, 3);
    assert!(t.eval_success_rate.is_nan());
    assert!(t.memory_bytes > stored * 50 * 25 * 4 && stats.memory_bytes == t.memory_bytes);

    let read = |real_only| pb::ReadEpisodesRequest {
        env_id: "FetchPush-v4".into(),
        real_only,
        ..Default::default()
    };
    let mut real = vec![];
    let mut s = client.read_episodes(read(true)).await.unwrap().into_inner();
    while let Some(e) = s.message().await.unwrap() {
        real.push(e);
    }
    assert_eq!(real.len(), 3);
    for (r, (ack, sent)) in real.iter().zip(acks.iter().zip(&sent)) {
        assert_eq!(
            (r.id, r.source_id, r.transform),
            (
                ack.episode_id,
                ack.episode_id,
                pb::TransformKind::Identity as i32
            )
        );
        let ep = r.episode.as_ref().unwrap();
        assert_eq!(
            (&ep.observations, &ep.actions, &ep.successes),
            (&sent.observations, &sent.actions, &sent.successes)
        );
    }
    let mut all = vec![];
    let mut s = client
        .read_episodes(read(false))
        .await
        .unwrap()
        .into_inner();
    while let Some(e) = s.message().await.unwrap() {
        all.push(e);
    }
    assert_eq!(all.len() as u64, stored);
    let copies: Vec<_> = all.iter().filter(|e| e.id != e.source_id).collect();
    assert!(
        copies
            .iter()
            .all(|c| acks.iter().any(|a| a.episode_id == c.source_id))
    );
    assert!(
        copies
            .iter()
            .any(|c| c.transform == pb::TransformKind::Rotation as i32 && c.angle < 0.0)
    );
    assert!(
        copies
            .iter()
            .any(|c| c.transform == pb::TransformKind::Reflection as i32 && c.angle == 0.0)
    );
    let paged = client
        .read_episodes(pb::ReadEpisodesRequest {
            after_id: all[0].id,
            limit: 2,
            ..read(false)
        })
        .await
        .unwrap()
        .into_inner();
    let mut paged_ids = vec![];
    let mut paged = paged;
    while let Some(e) = paged.message().await.unwrap() {
        paged_ids.push(e.id);
    }
    assert_eq!(paged_ids, vec![all[1].id, all[2].id]);
    server.stop().await;
}

/// Every row of a served batch is the transition t → t+1 of the stored trajectory that its
/// `episode_ids` and `steps` name, KER copies included, and every reward, of the HER goal and
/// of each GER copy, is the sparse reward written out here rather than the server's own
/// function: −1 when the achieved goal after the transition, ag[t+1], is farther than 0.05
/// from the goal, else 0.
#[tokio::test]
async fn batch_rows_are_steps_t_and_t_plus_one_of_stored_episodes() {
    let server = TestServer::start(free_config()).await;
    let mut client = server.client().await;
    let floats = |b: &[u8]| from_bytes("test", b).unwrap();
    for task in TaskTable::builtin().iter() {
        let env = task.env_id.as_str();
        let mut rng = SmallRng::seed_from_u64(31);
        // Achieved goals that move at every step, so a row of the wrong step shows.
        let sent = (0..4)
            .map(|_| synthetic::carried_episode(task, 50, &mut rng))
            .collect();
        insert_all(&mut client, sent).await;
        let mut stored = HashMap::new();
        let mut copies = HashSet::new();
        let mut s = client
            .read_episodes(pb::ReadEpisodesRequest {
                env_id: env.into(),
                ..Default::default()
            })
            .await
            .unwrap()
            .into_inner();
        while let Some(e) = s.message().await.unwrap() {
            if e.id != e.source_id {
                copies.insert(e.id);
            }
            let ep = e.episode.unwrap();
            let (obs, ag, actions) = (
                floats(&ep.observations),
                floats(&ep.achieved_goals),
                floats(&ep.actions),
            );
            stored.insert(e.id, (obs, ag, actions));
        }
        assert!(!copies.is_empty(), "{env}: KER copies are stored too");
        let batch = client
            .sample(pb::SampleRequest {
                env_id: env.into(),
                batch_size: 512,
                seed: 5,
                timeout_ms: 0,
            })
            .await
            .unwrap()
            .into_inner();
        let (d, b, goal_copies) = (
            task.obs_dim,
            batch.size as usize,
            batch.goal_copies as usize,
        );
        let (obs, next_obs, next_ag, actions, goals, rewards) = (
            floats(&batch.observations),
            floats(&batch.next_observations),
            floats(&batch.next_achieved_goals),
            floats(&batch.actions),
            floats(&batch.goals),
            floats(&batch.rewards),
        );
        assert_eq!(rewards.len(), goal_copies * b);
        // [HER goal, GER goals] × [reward −1, reward 0]
        let mut seen = [[0usize; 2]; 2];
        let mut from_copies = 0;
        for i in 0..b {
            let id = batch.episode_ids[i];
            let (ep_obs, ep_ag, ep_actions) = &stored[&id];
            let t = batch.steps[i] as usize;
            from_copies += copies.contains(&id) as usize;
            let at =
                |v: &[f32], width: usize, step: usize| v[step * width..(step + 1) * width].to_vec();
            assert_eq!(
                at(&obs, d, i),
                at(ep_obs, d, t),
                "{env} row {i}: observation {t} of episode {id}"
            );
            assert_eq!(
                at(&next_obs, d, i),
                at(ep_obs, d, t + 1),
                "{env} row {i}: next observation = observation {} of episode {id}",
                t + 1
            );
            let ag_next = at(ep_ag, 3, t + 1);
            assert_eq!(
                at(&next_ag, 3, i),
                ag_next,
                "{env} row {i}: next achieved goal = achieved goal {} of episode {id}",
                t + 1
            );
            assert_eq!(
                at(&actions, 4, i),
                at(ep_actions, 4, t),
                "{env} row {i}: action {t} of episode {id}"
            );
            for c in 0..goal_copies {
                let row = c * b + i;
                let g = at(&goals, 3, row);
                let distance = (0..3)
                    .map(|k| (ag_next[k] as f64 - g[k] as f64).powi(2))
                    .sum::<f64>()
                    .sqrt();
                if (distance - 0.05).abs() < 1e-6 {
                    continue; // on the threshold within f32 rounding: either reward is right
                }
                let expect = if distance > 0.05 { -1.0 } else { 0.0 };
                assert_eq!(
                    rewards[row], expect,
                    "{env} goal copy {c} of row {i}: ag[t+1] {ag_next:?}, goal {g:?}"
                );
                seen[(c > 0) as usize][(expect == 0.0) as usize] += 1;
            }
        }
        assert!(from_copies > 0, "{env}: some rows come from KER copies");
        let kinds = if goal_copies > 1 { 2 } else { 1 };
        for (kind, counts) in seen.iter().enumerate().take(kinds) {
            assert!(
                counts.iter().all(|&n| n > 0),
                "{env}: rewards of both values for goal kind {kind} (0: HER, 1: GER): {counts:?}"
            );
        }
    }
    server.stop().await;
}

#[tokio::test]
async fn eval_episodes_count_in_success_rates_but_are_not_stored() {
    let server = TestServer::start(free_config()).await;
    let mut client = server.client().await;
    let mut good = push_episode(1);
    *good.successes.last_mut().unwrap() = true;
    good.eval = true;
    let mut bad = push_episode(2);
    *bad.successes.last_mut().unwrap() = false;
    bad.eval = true;
    let acks = insert_all(&mut client, vec![good, bad, push_episode(3)]).await;
    assert_eq!(
        (
            acks[0].episode_id,
            acks[0].copies_stored,
            acks[0].error_code
        ),
        (0, 0, 0)
    );
    let t = &table_stats(&mut client).await.tables[0];
    assert_eq!(
        (
            t.eval_episodes,
            t.eval_successes,
            t.recent_eval_episodes,
            t.eval_success_rate
        ),
        (2, 1, 2, 0.5)
    );
    assert_eq!((t.real_episodes, t.recent_train_episodes), (1, 1));
    assert_eq!(t.actors[0].eval_episodes, 2);
    server.stop().await;
}

#[tokio::test]
async fn bad_episodes_are_refused_by_field_and_harm_nothing() {
    let server = TestServer::start(free_config()).await;
    let mut client = server.client().await;
    insert_all(&mut client, vec![push_episode(1)]).await;
    let before = table_stats(&mut client).await.tables[0].clone();

    let mut cases: Vec<(pb::Episode, &str)> = vec![];
    let mut e = push_episode(2);
    e.env_id = "FetchPush-v9".into();
    cases.push((e, "env_id: unknown env \"FetchPush-v9\""));
    let mut e = push_episode(3);
    edit("observations", &mut e.observations, |v| v.truncate(51 * 10)).unwrap();
    cases.push((e, "observations: 510 values, expected 1275"));
    let mut e = push_episode(4);
    edit("actions", &mut e.actions, |v| v.truncate(v.len() - 1)).unwrap();
    cases.push((e, "actions: 199 values, expected 196"));
    let mut e = push_episode(5);
    e.successes.pop();
    cases.push((e, "successes: 49 values, expected 50"));
    let mut e = push_episode(6);
    edit("achieved_goals", &mut e.achieved_goals, |v| v[7] = f32::NAN).unwrap();
    cases.push((e, "achieved_goals: value NaN at index 7"));
    let mut e = push_episode(7);
    edit("desired_goal", &mut e.desired_goal, |v| {
        v[1] = f32::INFINITY
    })
    .unwrap();
    cases.push((e, "desired_goal: value inf at index 1"));
    let mut e = push_episode(12);
    edit("observations", &mut e.observations, |v| v[30] = 3e38).unwrap();
    cases.push((e, "observations: value 300000000000000000000000000000000000000 at index 30 is beyond ±1000000"));
    let mut e = push_episode(8);
    edit("desired_goal", &mut e.desired_goal, |v| v.push(0.0)).unwrap();
    cases.push((e, "desired_goal: 4 values, expected 3"));
    let mut e = push_episode(13);
    e.actor_id = "x".repeat(129);
    cases.push((e, "actor_id: 129 bytes, more than 128"));
    cases.push((
        synthetic::episode(
            TaskTable::builtin().find("FetchPush-v4").unwrap(),
            1001,
            &mut SmallRng::seed_from_u64(9),
        ),
        "actions: 1001 steps is more than the server's limit of 1000",
    ));
    let mut e = push_episode(10);
    e.actions.clear();
    cases.push((e, "actions: the episode has no steps"));
    let mut e = push_episode(13);
    e.achieved_goals.truncate(e.achieved_goals.len() - 2);
    cases.push((
        e,
        "achieved_goals: 610 bytes is not a whole number of 4-byte floats",
    ));

    let n = cases.len();
    let expected: Vec<&str> = cases.iter().map(|c| c.1).collect();
    let mut episodes: Vec<pb::Episode> = cases.into_iter().map(|c| c.0).collect();
    episodes.push(push_episode(11));
    let acks = insert_all(&mut client, episodes).await;
    for (ack, want) in acks.iter().zip(&expected) {
        assert_eq!(ack.error_code, Code::InvalidArgument as i32, "{want}");
        assert!(
            ack.error.starts_with(want),
            "{:?} should start with {want:?}",
            ack.error
        );
        assert_eq!(ack.episode_id, 0);
    }
    assert_eq!(
        acks[n].error_code, 0,
        "the stream goes on after bad episodes"
    );

    let stats = table_stats(&mut client).await;
    assert_eq!(stats.invalid_episodes, n as u64);
    let after = &stats.tables[0];
    assert_eq!(after.real_episodes, before.real_episodes + 1);
    assert_eq!(
        after.inserted_real_transitions,
        before.inserted_real_transitions + 50
    );
    server.stop().await;
}

#[tokio::test]
async fn an_oversize_message_is_refused_and_the_server_keeps_serving() {
    let server = TestServer::start(free_config()).await;
    let mut client = server.client().await.max_encoding_message_size(64 << 20);
    let mut huge = push_episode(1);
    huge.observations = to_bytes(vec![0.5; 2_000_000]);
    let (tx, rx) = mpsc::channel(1);
    tx.send(huge).await.unwrap();
    drop(tx);
    let result = match client.insert(ReceiverStream::new(rx)).await {
        Err(status) => Err(status),
        Ok(r) => r.into_inner().message().await,
    };
    let status = result.expect_err("an 8 MB episode is over the 4 MiB limit");
    assert_eq!(status.code(), Code::ResourceExhausted, "{status:?}");
    assert!(
        status.message().starts_with("episode: ")
            && status.message().contains("--max-message-bytes"),
        "{status:?}"
    );
    let acks = insert_all(&mut client, vec![push_episode(2)]).await;
    assert_eq!(acks[0].error_code, 0);
    server.stop().await;
}

#[tokio::test]
async fn bad_sample_requests_get_clear_statuses() {
    let config = ReplayConfig {
        rate_limit: RateLimiterConfig {
            min_size: 1000,
            ..RateLimiterConfig::off()
        },
        ..free_config()
    };
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    let no_table = client
        .sample(pb::SampleRequest::default())
        .await
        .unwrap_err();
    assert_eq!(no_table.code(), Code::InvalidArgument);
    assert!(no_table.message().starts_with("env_id"), "{no_table:?}");
    let unknown = client
        .sample(pb::SampleRequest {
            env_id: "CartPole-v1".into(),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(unknown.code(), Code::InvalidArgument);
    assert!(
        unknown.message().contains("FetchPush-v4"),
        "the message lists the known envs: {unknown:?}"
    );
    let push = |batch_size, timeout_ms| pb::SampleRequest {
        env_id: "FetchPush-v4".into(),
        batch_size,
        timeout_ms,
        seed: 0,
    };
    let too_big = client.sample(push(100_000, 0)).await.unwrap_err();
    assert_eq!(too_big.code(), Code::ResourceExhausted);
    assert!(too_big.message().starts_with("batch_size"), "{too_big:?}");
    insert_all(&mut client, vec![push_episode(1)]).await;
    let waited = client.sample(push(256, 50)).await.unwrap_err();
    assert_eq!(waited.code(), Code::DeadlineExceeded);
    assert!(
        waited.message().contains("50 of the 1000 real transitions"),
        "{waited:?}"
    );
    let stream = client
        .sample_stream(pb::SampleStreamRequest {
            request: Some(push(100_000, 0)),
            count: 1,
        })
        .await
        .unwrap_err();
    assert_eq!(stream.code(), Code::ResourceExhausted);
    server.stop().await;
}

#[tokio::test]
async fn sample_stream_delivers_the_count_and_seeds_reproduce() {
    let server = TestServer::start(free_config()).await;
    let mut client = server.client().await;
    insert_all(&mut client, (1..=4).map(push_episode).collect()).await;
    let request = pb::SampleRequest {
        env_id: "FetchPush-v4".into(),
        batch_size: 32,
        seed: 99,
        timeout_ms: 0,
    };
    let mut stream = client
        .sample_stream(pb::SampleStreamRequest {
            request: Some(request.clone()),
            count: 5,
        })
        .await
        .unwrap()
        .into_inner();
    let mut batches = vec![];
    while let Some(b) = stream.message().await.unwrap() {
        batches.push(b);
    }
    assert_eq!(batches.len(), 5);
    assert_ne!(
        batches[0].goals, batches[1].goals,
        "each streamed batch is a new draw"
    );
    let a = client.sample(request.clone()).await.unwrap().into_inner();
    let b = client.sample(request).await.unwrap().into_inner();
    assert_eq!(a, b);
    assert_eq!(
        a, batches[0],
        "the stream's first batch uses the request's seed"
    );
    server.stop().await;
}

#[tokio::test]
async fn health_and_reflection_answer() {
    let server = TestServer::start(free_config()).await;
    let channel = Channel::from_shared(server.addr.clone())
        .unwrap()
        .connect()
        .await
        .unwrap();
    let ask = |service: &'static str| {
        admin::health(
            channel.clone(),
            &server.addr,
            service,
            Duration::from_secs(5),
        )
    };
    for service in ["", "ker.v1.ReplayService"] {
        assert_eq!(
            ask(service).await.unwrap(),
            ServingStatus::Serving,
            "{service:?}"
        );
    }
    let unknown = ask("ker.v1.Nope").await.unwrap_err().to_string();
    assert!(
        unknown.contains("no service \"ker.v1.Nope\" (--service"),
        "{unknown}"
    );

    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    let mut reflection = ServerReflectionClient::new(channel);
    let request = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut responses = reflection
        .server_reflection_info(tokio_stream::iter([request]))
        .await
        .unwrap()
        .into_inner();
    let Some(MessageResponse::ListServicesResponse(list)) =
        responses.message().await.unwrap().unwrap().message_response
    else {
        panic!("expected a service list");
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    assert!(
        names.contains(&"ker.v1.ReplayService".to_string()),
        "{names:?}"
    );
    assert!(
        names.contains(&"grpc.health.v1.Health".to_string()),
        "{names:?}"
    );
    server.stop().await;
}

#[tokio::test]
async fn the_operators_calls_to_an_address_without_a_server_say_so() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = format!("http://{}", listener.local_addr().unwrap());
    drop(listener);
    let channel = || Channel::from_shared(addr.clone()).unwrap().connect_lazy();
    let stats = admin::stats(channel(), Default::default(), &addr)
        .await
        .unwrap_err();
    assert!(
        matches!(stats, admin::AdminError::Unreachable { .. }),
        "{stats}"
    );
    assert!(
        stats.to_string().contains("start it with `replay serve`"),
        "{stats}"
    );
    let health = admin::health(channel(), &addr, "", Duration::from_secs(5))
        .await
        .unwrap_err();
    assert!(
        matches!(health, admin::AdminError::NoHealth { .. }),
        "{health}"
    );
    assert!(health.to_string().contains("is the server up?"), "{health}");
}

#[tokio::test]
async fn a_health_question_to_a_listener_that_never_answers_gives_up_at_its_timeout() {
    // Bound but never accepted: the connection opens, and nothing speaks HTTP/2 on it.
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = format!("http://{}", listener.local_addr().unwrap());
    let channel = Channel::from_shared(addr.clone()).unwrap().connect_lazy();
    let asked = std::time::Instant::now();
    let err = admin::health(channel, &addr, "", Duration::from_millis(200))
        .await
        .unwrap_err();
    assert!(asked.elapsed() < Duration::from_secs(10), "{err}");
    assert!(
        err.to_string()
            .ends_with("did not answer within 200 ms (--timeout-ms)"),
        "{err}"
    );
    drop(listener);
}

#[tokio::test]
async fn shutdown_ends_open_streams() {
    let config = ReplayConfig {
        rate_limit: RateLimiterConfig {
            min_size: 1_000_000,
            ..RateLimiterConfig::off()
        },
        ..free_config()
    };
    let server = TestServer::start(config).await;
    let mut client = server.client().await;
    // A learner waiting on the limiter and an actor with an idle stream.
    let request = pb::SampleRequest {
        env_id: "FetchPush-v4".into(),
        ..Default::default()
    };
    let mut batches = client
        .sample_stream(pb::SampleStreamRequest {
            request: Some(request),
            count: 0,
        })
        .await
        .unwrap()
        .into_inner();
    let (tx, rx) = mpsc::channel(1);
    tx.send(push_episode(1)).await.unwrap();
    let mut acks = client
        .insert(ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(acks.message().await.unwrap().unwrap().error_code, 0);
    server.stop().await;
    assert!(
        matches!(acks.message().await, Ok(None) | Err(_)),
        "the insert stream ended"
    );
    assert!(
        matches!(batches.message().await, Ok(None) | Err(_)),
        "the sample stream ended"
    );
    drop(tx);
}
