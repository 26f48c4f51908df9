//! An operator's questions to a running server, which `replay stats` and `replay health`
//! ask: its statistics (as the gRPC answer, or as a table for a terminal) and its health.
//!
//! Each call takes a channel the caller made (`ker_runtime::access::ClientArgs` makes one
//! with the TLS and token settings), so these work against any address the flags reach.

use std::time::Duration;

use ker_proto::v1 as pb;
use ker_runtime::access::SendToken;
use pb::replay_service_client::ReplayServiceClient;
use tonic::transport::Channel;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};

/// Why a question got no answer; each message says what to check.
#[derive(Debug, thiserror::Error)]
pub enum AdminError {
    #[error(
        "cannot reach the replay server at {addr} (start it with `replay serve`, or pass --addr): {message}"
    )]
    Unreachable { addr: String, message: String },
    #[error("{addr}: {message}")]
    Refused { addr: String, message: String },
    #[error("cannot ask {addr} (is the server up? pass --addr): {code:?}: {message}")]
    NoHealth {
        addr: String,
        code: tonic::Code,
        message: String,
    },
    #[error("{addr} knows no service {service:?} (--service; empty asks about the server)")]
    UnknownService { addr: String, service: String },
    #[error("{addr} did not answer within {timeout_ms} ms (--timeout-ms)")]
    Timeout { addr: String, timeout_ms: u128 },
}

/// The server's statistics, as its Stats call answers them.
pub async fn stats(
    channel: Channel,
    token: SendToken,
    addr: &str,
) -> Result<pb::StatsResponse, AdminError> {
    let mut client = ReplayServiceClient::with_interceptor(channel, token);
    match client.stats(pb::StatsRequest {}).await {
        Ok(reply) => Ok(reply.into_inner()),
        Err(s) if s.code() == tonic::Code::Unavailable => Err(AdminError::Unreachable {
            addr: addr.to_owned(),
            message: s.message().to_owned(),
        }),
        Err(s) => Err(AdminError::Refused {
            addr: addr.to_owned(),
            message: s.message().to_owned(),
        }),
    }
}

/// What a gRPC server (the replay server or the learner) says of `service`'s health (empty:
/// the server as a whole), within `timeout`.
pub async fn health(
    channel: Channel,
    addr: &str,
    service: &str,
    timeout: Duration,
) -> Result<ServingStatus, AdminError> {
    let mut client = HealthClient::new(channel);
    let ask = client.check(HealthCheckRequest {
        service: service.to_owned(),
    });
    match tokio::time::timeout(timeout, ask).await {
        Ok(Ok(reply)) => Ok(reply.into_inner().status()),
        Ok(Err(s)) if s.code() == tonic::Code::NotFound => Err(AdminError::UnknownService {
            addr: addr.to_owned(),
            service: service.to_owned(),
        }),
        Ok(Err(s)) => Err(AdminError::NoHealth {
            addr: addr.to_owned(),
            code: s.code(),
            message: s.message().to_owned(),
        }),
        Err(_) => Err(AdminError::Timeout {
            addr: addr.to_owned(),
            timeout_ms: timeout.as_millis(),
        }),
    }
}

/// One row per table, one column per figure, then each table's actors.
pub fn stats_table(s: &pb::StatsResponse) -> String {
    let mut out = format!(
        "uptime {:.0} s, {} invalid episodes refused, {:.1} MiB stored\n",
        s.uptime_s,
        s.invalid_episodes,
        s.memory_bytes as f64 / (1 << 20) as f64
    );
    if let Some(shm) = s.shm.as_ref().filter(|m| !m.service.is_empty()) {
        out.push_str(&format!(
            "shared memory {:?}: {} episodes in {} requests, {} malformed, {} acks undelivered, {} dead actors reclaimed\n",
            shm.service, shm.episodes, shm.requests, shm.malformed, shm.undelivered_acks, shm.dead_actors
        ));
    }
    if s.tables.is_empty() {
        out.push_str("no tables yet (no episode received)\n");
        return out;
    }
    out.push_str(&format!(
        "{:<22} {:>9} {:>10} {:>9} {:>10} {:>8} {:>8} {:>9} {:>9} {:>7} {:>7} {:>7}\n",
        "env",
        "real ep",
        "real tr",
        "aug ep",
        "aug tr",
        "rejected",
        "evicted",
        "ins/s",
        "smp/s",
        "spi",
        "train",
        "eval"
    ));
    for t in &s.tables {
        out.push_str(&format!(
            "{:<22} {:>9} {:>10} {:>9} {:>10} {:>8} {:>8} {:>9.0} {:>9.0} {:>7.1} {:>7.2} {:>7.2}\n",
            t.env_id,
            t.real_episodes,
            t.real_transitions,
            t.augmented_episodes,
            t.augmented_transitions,
            t.copies_rejected,
            t.evicted_episodes,
            t.inserts_per_s,
            t.samples_per_s,
            t.samples_per_insert,
            t.train_success_rate,
            t.eval_success_rate
        ));
    }
    for t in &s.tables {
        for a in &t.actors {
            out.push_str(&format!(
                "  {} actor {:<20} {:>7} episodes {:>9} transitions {:>5} eval, policy v{}\n",
                t.env_id,
                a.actor_id,
                a.episodes,
                a.transitions,
                a.eval_episodes,
                a.last_policy_version
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_has_a_row_per_table_under_the_header_and_then_each_actor() {
        let table = |env: &str, real: u64, actor: &str| pb::TableStats {
            env_id: env.into(),
            real_episodes: real,
            samples_per_insert: 2.5,
            actors: vec![pb::ActorStats {
                actor_id: actor.into(),
                episodes: real,
                last_policy_version: 7,
                ..Default::default()
            }],
            ..Default::default()
        };
        let s = pb::StatsResponse {
            tables: vec![
                table("FetchPush-v4", 3, "a0"),
                table("FetchReach-v4", 5, "b1"),
            ],
            ..Default::default()
        };
        let text = stats_table(&s);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 6, "{text}");
        assert!(
            lines[1].starts_with("env ") && lines[1].ends_with("eval"),
            "{text}"
        );
        let row: Vec<&str> = lines[2].split_whitespace().collect();
        assert_eq!(
            (row[0], row[1], row[9]),
            ("FetchPush-v4", "3", "2.5"),
            "{text}"
        );
        assert!(lines[3].starts_with("FetchReach-v4 "), "{text}");
        assert!(
            lines[5].contains("FetchReach-v4 actor b1") && lines[5].ends_with("policy v7"),
            "{text}"
        );
    }

    #[test]
    fn an_empty_server_says_it_has_no_tables_yet() {
        let text = stats_table(&pb::StatsResponse::default());
        assert!(
            text.ends_with("no tables yet (no episode received)\n"),
            "{text}"
        );
    }
}
