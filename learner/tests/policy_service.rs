//! The policy service on a real port: GetPolicy skips weights the caller has, WatchPolicy
//! streams every newer version, and shutdown ends the streams.

use std::time::Duration;

use ker_proto::v1 as pb;
use learner::policy_service::{Publisher, serve};
use learner::wiring::PolicySink;
use pb::policy_service_client::PolicyServiceClient;
use tokio_util::sync::CancellationToken;

fn policy(version: u64) -> pb::Policy {
    pb::Policy {
        version,
        env_id: "FetchReach-v4".into(),
        layers: vec![pb::Layer {
            inputs: 1,
            outputs: 1,
            weight: vec![version as f32],
            bias: vec![0.0],
            activation: 2,
        }],
        max_action: 1.0,
        ..Default::default()
    }
}

#[tokio::test]
async fn get_and_watch_follow_the_published_versions() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = format!("http://{}", listener.local_addr().unwrap());
    let publisher = Publisher::default();
    let stop = CancellationToken::new();
    let server = tokio::spawn(serve(
        publisher.clone(),
        listener,
        Default::default(),
        stop.clone(),
    ));
    let mut client = PolicyServiceClient::connect(addr).await.unwrap();

    let none = client
        .get_policy(pb::PolicyRequest { have_version: 0 })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((none.version, none.layers.len()), (0, 0), "no policy yet");
    publisher.publish(policy(1));
    let full = client
        .get_policy(pb::PolicyRequest { have_version: 0 })
        .await
        .unwrap()
        .into_inner();
    assert_eq!((full.version, full.layers.len()), (1, 1));
    let same = client
        .get_policy(pb::PolicyRequest { have_version: 1 })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        (same.version, same.layers.len()),
        (1, 0),
        "a caller with v1 gets the header only"
    );

    let mut watch = client
        .watch_policy(pb::PolicyRequest { have_version: 0 })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(
        watch.message().await.unwrap().unwrap().version,
        1,
        "the current version first"
    );
    publisher.publish(policy(2));
    let next = tokio::time::timeout(Duration::from_secs(5), watch.message())
        .await
        .unwrap()
        .unwrap()
        .unwrap();
    assert_eq!((next.version, next.layers[0].weight[0]), (2, 2.0));

    stop.cancel();
    let ended = tokio::time::timeout(Duration::from_secs(5), watch.message())
        .await
        .expect("the stream ends");
    assert!(matches!(ended, Ok(None) | Err(_)));
    tokio::time::timeout(Duration::from_secs(5), server)
        .await
        .unwrap()
        .unwrap()
        .unwrap();
}
