//! Access control end to end on loopback: with a token, calls without it (or with another)
//! get UNAUTHENTICATED naming the header while health stays open; with TLS, a client that
//! trusts the CA gets in and a plain-text one does not; a non-loopback address without TLS
//! and a token is refused before anything is bound.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::Duration;

use ker_proto::v1 as pb;
use ker_runtime::access::{AccessError, ClientArgs, ServerAccess, ServerArgs};
use pb::replay_service_client::ReplayServiceClient;
use replay::server::{Replay, ReplayConfig};
use replay::service::{MessageLimits, serve};
use tonic::Code;
use tonic_health::pb::health_client::HealthClient;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ker-access-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A CA and a certificate for 127.0.0.1 signed by it, made by `deploy/tls-files.sh` as a
/// user's would be.
fn certificates(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/tls-files.sh");
    let out_dir = dir.join("tls");
    let out = Command::new(&script)
        .arg("--out")
        .arg(&out_dir)
        .args(["--days", "1"])
        .output()
        .unwrap_or_else(|e| panic!("{}: {e}", script.display()));
    assert!(
        out.status.success(),
        "{}: {}",
        script.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    (
        out_dir.join("ca.pem"),
        out_dir.join("server.pem"),
        out_dir.join("server.key"),
    )
}

async fn start(access: ServerAccess) -> std::net::SocketAddr {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let replay = Arc::new(Replay::new(ReplayConfig::default()).unwrap());
    tokio::spawn(serve(
        replay,
        listener,
        MessageLimits::default(),
        access,
        std::future::pending(),
    ));
    addr
}

fn token_file(dir: &Path, token: &str) -> PathBuf {
    let path = dir.join(format!("token-{}", token.len()));
    std::fs::write(&path, format!("{token}\n")).unwrap();
    path
}

async fn stats(client: &ClientArgs, addr: &str) -> Result<pb::StatsResponse, tonic::Status> {
    let (channel, token) = client.connect_lazy(addr).unwrap();
    let mut c = ReplayServiceClient::with_interceptor(channel, token);
    tokio::time::timeout(Duration::from_secs(10), c.stats(pb::StatsRequest {}))
        .await
        .expect("answers")
        .map(|r| r.into_inner())
}

#[tokio::test]
async fn a_token_is_required_from_every_caller_but_health() {
    let dir = scratch("token");
    let good = token_file(&dir, "s3cret-token");
    let server = ServerArgs {
        client: ClientArgs {
            token_file: Some(good.clone()),
            tls_ca: None,
        },
        ..ServerArgs::default()
    };
    let addr = format!(
        "http://{}",
        start(server.resolve("127.0.0.1:0".parse().unwrap()).unwrap()).await
    );

    let none = stats(&ClientArgs::default(), &addr).await.unwrap_err();
    assert_eq!(none.code(), Code::Unauthenticated);
    assert!(
        none.message().contains("authorization: missing"),
        "{}",
        none.message()
    );
    let wrong = ClientArgs {
        token_file: Some(token_file(&dir, "not-the-token")),
        tls_ca: None,
    };
    let refused = stats(&wrong, &addr).await.unwrap_err();
    assert_eq!(
        (refused.code(), refused.message().contains("wrong token")),
        (Code::Unauthenticated, true),
        "{refused:?}"
    );
    let right = ClientArgs {
        token_file: Some(good),
        tls_ca: None,
    };
    assert!(stats(&right, &addr).await.is_ok());

    // Inserting is refused too, before any episode is read.
    let (channel, token) = ClientArgs::default().connect_lazy(&addr).unwrap();
    let mut anonymous = ReplayServiceClient::with_interceptor(channel.clone(), token);
    let insert = anonymous
        .insert(tokio_stream::iter(vec![pb::Episode::default()]))
        .await
        .unwrap_err();
    assert_eq!(insert.code(), Code::Unauthenticated);
    // Probes need no token.
    let health = HealthClient::new(channel)
        .check(tonic_health::pb::HealthCheckRequest::default())
        .await
        .unwrap();
    assert_eq!(health.into_inner().status, 1, "SERVING");
}

#[tokio::test]
async fn tls_lets_in_clients_that_trust_the_ca_and_no_plain_text() {
    let dir = scratch("tls");
    let (ca, cert, key) = certificates(&dir);
    let token = token_file(&dir, "tls-token");
    let server = ServerArgs {
        client: ClientArgs {
            token_file: Some(token.clone()),
            tls_ca: None,
        },
        tls_cert: Some(cert),
        tls_key: Some(key),
        ..ServerArgs::default()
    };
    let port = start(server.resolve("127.0.0.1:0".parse().unwrap()).unwrap())
        .await
        .port();
    let trusted = ClientArgs {
        token_file: Some(token.clone()),
        tls_ca: Some(ca),
    };
    assert!(
        stats(&trusted, &format!("https://127.0.0.1:{port}"))
            .await
            .is_ok()
    );
    let plain = ClientArgs {
        token_file: Some(token),
        tls_ca: None,
    };
    assert!(
        stats(&plain, &format!("http://127.0.0.1:{port}"))
            .await
            .is_err(),
        "plain text is not served"
    );
    assert!(matches!(
        plain.connect_lazy(&format!("https://127.0.0.1:{port}")),
        Err(AccessError::NoCa { .. })
    ));
}

#[test]
fn remote_addresses_need_tls_and_a_token() {
    let remote = "0.0.0.0:50051".parse().unwrap();
    let err = ServerArgs::default()
        .resolve(remote)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("--tls-cert")
            && err.contains("--token-file")
            && err.contains("--insecure-remote"),
        "{err}"
    );
    assert!(
        ServerArgs {
            insecure_remote: true,
            ..ServerArgs::default()
        }
        .resolve(remote)
        .is_ok()
    );
    let half = ServerArgs {
        tls_cert: Some("cert.pem".into()),
        ..ServerArgs::default()
    };
    assert!(matches!(half.resolve(remote), Err(AccessError::HalfTls)));

    // The binary refuses before binding or restoring anything, with the same message.
    let out = Command::new(env!("CARGO_BIN_EXE_replay"))
        .args(["serve", "--listen", "0.0.0.0:0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("is not a loopback address"), "{stderr}");
}

#[tokio::test]
async fn one_connection_gets_at_most_its_stream_limit() {
    let server = ServerArgs {
        max_streams_per_connection: 2,
        ..ServerArgs::default()
    };
    let addr = format!(
        "http://{}",
        start(server.resolve("127.0.0.1:0".parse().unwrap()).unwrap()).await
    );
    let (channel, token) = ClientArgs::default().connect_lazy(&addr).unwrap();
    let client = ReplayServiceClient::with_interceptor(channel, token);
    // Two sample streams on an empty table stay open, waiting for data.
    let waiting = pb::SampleRequest {
        env_id: "FetchPush-v4".into(),
        batch_size: 8,
        seed: 0,
        timeout_ms: 60_000,
    };
    let mut open = Vec::new();
    for _ in 0..2 {
        let mut c = client.clone();
        let request = pb::SampleStreamRequest {
            request: Some(waiting.clone()),
            count: 0,
        };
        open.push(c.sample_stream(request).await.unwrap().into_inner());
    }
    // A third call on the same connection waits for a free stream...
    let mut c = client.clone();
    let mut third = Box::pin(async move { c.stats(pb::StatsRequest {}).await });
    assert!(
        tokio::time::timeout(Duration::from_millis(500), &mut third)
            .await
            .is_err(),
        "the third call is held back"
    );
    // ...and goes through once one closes.
    drop(open.pop());
    assert!(
        tokio::time::timeout(Duration::from_secs(10), third)
            .await
            .expect("answered")
            .is_ok()
    );
}

#[test]
fn the_servers_help_lists_only_the_access_flags_a_server_uses() {
    let help = |subcommand: &str| {
        let out = Command::new(env!("CARGO_BIN_EXE_replay"))
            .args([subcommand, "--help"])
            .output()
            .unwrap();
        assert!(out.status.success());
        String::from_utf8(out.stdout).unwrap()
    };
    let serve = help("serve");
    assert!(
        serve.contains("--tls-cert") && serve.contains("--token-file"),
        "{serve}"
    );
    // The CA a client verifies a server with: a replay server dials nothing.
    assert!(!serve.contains("--tls-ca"), "{serve}");
    assert!(help("stats").contains("--tls-ca"));
}
