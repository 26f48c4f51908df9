//! The Prometheus endpoint both servers offer with `--metrics-listen ADDR`: a plain-HTTP
//! `GET /metrics` in the text exposition format, served by `metrics-exporter-prometheus`
//! on the process's tokio runtime. Each crate records its own metrics through the
//! `metrics` facade (`replay::metrics`, `learner::metrics`); without `--metrics-listen` no
//! recorder is installed and every record is a no-op.
//!
//! The endpoint has no TLS and no token (Prometheus scrapes plain HTTP): it shows counts,
//! sizes, timings and actor ids, never episodes or weights. Bind it to loopback or to a
//! private network; `docs/operations.md`, "Prometheus metrics", lists every name.

use std::net::SocketAddr;

use metrics_exporter_prometheus::{Matcher, PrometheusBuilder};

/// The `--metrics-listen` flag, the same on both servers.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct MetricsArgs {
    /// Serve Prometheus metrics at http://ADDR/metrics (plain HTTP, no token: loopback or a
    /// private network only), e.g. 127.0.0.1:9091; off when unset.
    #[arg(long, value_name = "ADDR")]
    pub metrics_listen: Option<SocketAddr>,
}

/// Why the endpoint could not start.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error(
        "cannot serve metrics on {addr} (is another process there? pick another with --metrics-listen): {source}"
    )]
    Start {
        addr: SocketAddr,
        source: metrics_exporter_prometheus::BuildError,
    },
}

/// Upper bounds of the buckets of every `*_seconds` histogram: 10 µs to 30 s, about three
/// per decade, so that fsyncs, rate-limiter waits and batch waits all land inside.
const SECONDS_BUCKETS: &[f64] = &[
    1e-5, 2.5e-5, 1e-4, 2.5e-4, 5e-4, 1e-3, 2.5e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.25, 0.5, 1.0,
    2.5, 5.0, 10.0, 30.0,
];

/// Installs the global recorder and starts serving it on `addr`, inside the current tokio
/// runtime (call it with one entered); a taken address is an error here, not later.
/// Metrics registered before this call stay no-ops: install before building the parts
/// that hold metric handles.
pub fn install(addr: SocketAddr) -> Result<(), MetricsError> {
    let start = |source| MetricsError::Start { addr, source };
    PrometheusBuilder::new()
        .with_http_listener(addr)
        .set_buckets_for_metric(Matcher::Suffix("_seconds".into()), SECONDS_BUCKETS)
        .map_err(start)?
        .install()
        .map_err(start)?;
    tracing::info!(%addr, "serving Prometheus metrics at /metrics");
    Ok(())
}
