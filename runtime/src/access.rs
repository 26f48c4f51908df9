//! Who may call the system's servers, and how clients prove it.
//!
//! A server listens on loopback unless told otherwise; on any other address it refuses to
//! start without TLS (rustls: `--tls-cert`, `--tls-key`) and a shared token
//! (`--token-file`), unless `--insecure-remote` says the network is trusted (a private
//! compose or cluster network). With a token, every call but gRPC health must carry
//! `authorization: Bearer <token>`, or it gets UNAUTHENTICATED; health stays open for
//! container and Kubernetes probes, which cannot send headers and learn nothing from it.
//! Clients send the token from the same `--token-file` and verify a TLS server against
//! `--tls-ca` (an `https://` address).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use tonic::metadata::MetadataValue;
use tonic::service::Interceptor;
use tonic::transport::{
    Certificate, Channel, ClientTlsConfig, Endpoint, Identity, ServerTlsConfig,
};
use tonic::{Request, Status};

/// Why access could not be set up; each message names the flag to fix.
#[derive(Debug, thiserror::Error)]
pub enum AccessError {
    #[error("cannot read {flag} {path}: {source}")]
    Read {
        flag: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{flag} {path} is empty; put the shared token in it")]
    EmptyToken { flag: &'static str, path: PathBuf },
    #[error(
        "{flag} {path}: the token must be printable ASCII without spaces (it travels in a header)"
    )]
    BadToken { flag: &'static str, path: PathBuf },
    #[error("--tls-cert and --tls-key go together; give both or neither")]
    HalfTls,
    #[error(
        "--listen {addr} is not a loopback address: serving other hosts needs --tls-cert, --tls-key and --token-file \
         (or --insecure-remote on a network you trust, such as a private compose or cluster network)"
    )]
    RemoteWithoutProtection { addr: SocketAddr },
    #[error("{addr:?} is https:// but no --tls-ca was given to verify the server with")]
    NoCa { addr: String },
    #[error("{addr:?} is not an address like http://127.0.0.1:50051 or https://replay:50051")]
    BadAddress { addr: String },
    #[error("TLS set-up failed: {0}")]
    Tls(#[from] tonic::transport::Error),
}

fn read(flag: &'static str, path: &Path) -> Result<Vec<u8>, AccessError> {
    std::fs::read(path).map_err(|source| AccessError::Read {
        flag,
        path: path.to_owned(),
        source,
    })
}

/// The token in `path`, surrounding whitespace dropped.
pub fn read_token(path: &Path) -> Result<Arc<str>, AccessError> {
    let text = String::from_utf8_lossy(&read("--token-file", path)?)
        .trim()
        .to_owned();
    if text.is_empty() {
        return Err(AccessError::EmptyToken {
            flag: "--token-file",
            path: path.to_owned(),
        });
    }
    if !text.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(AccessError::BadToken {
            flag: "--token-file",
            path: path.to_owned(),
        });
    }
    Ok(text.into())
}

/// What a client needs to call a server.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct ClientArgs {
    /// File holding the shared token sent as `authorization: Bearer <token>` (servers started
    /// with --token-file require it). Default: none.
    #[arg(long, env = "KER_TOKEN_FILE")]
    pub token_file: Option<PathBuf>,
    /// PEM file of the CA that signed the servers' TLS certificates, for https:// addresses.
    /// Default: none (plain-text http:// only).
    #[arg(long, env = "KER_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
}

/// Concurrent calls one client connection may have open unless `--max-streams-per-connection` says.
pub const DEFAULT_MAX_STREAMS: u32 = 64;

/// What a server needs to decide who may call it.
#[derive(Debug, Clone, clap::Args)]
pub struct ServerArgs {
    #[command(flatten)]
    pub client: ClientArgs,
    /// PEM certificate chain to serve TLS with (with --tls-key). Default: plain text.
    #[arg(long, env = "KER_TLS_CERT")]
    pub tls_cert: Option<PathBuf>,
    /// PEM private key of --tls-cert.
    #[arg(long, env = "KER_TLS_KEY")]
    pub tls_key: Option<PathBuf>,
    /// Allow a non-loopback --listen without TLS and a token, for a network only the
    /// system's own containers share. Default: refused.
    #[arg(long, env = "KER_INSECURE_REMOTE")]
    pub insecure_remote: bool,
    /// Concurrent calls one client connection may have open (HTTP/2 streams); more wait.
    #[arg(long, default_value_t = DEFAULT_MAX_STREAMS)]
    pub max_streams_per_connection: u32,
}

impl Default for ServerArgs {
    fn default() -> Self {
        Self {
            client: ClientArgs::default(),
            tls_cert: None,
            tls_key: None,
            insecure_remote: false,
            max_streams_per_connection: DEFAULT_MAX_STREAMS,
        }
    }
}

/// A server's access settings, checked.
#[derive(Debug, Clone)]
pub struct ServerAccess {
    tls: Option<ServerTlsConfig>,
    /// Wraps every service but health.
    pub token: RequireToken,
    max_streams: u32,
}

impl Default for ServerAccess {
    /// Loopback, plain text, no token: what tests and benchmarks use.
    fn default() -> Self {
        Self {
            tls: None,
            token: RequireToken::default(),
            max_streams: DEFAULT_MAX_STREAMS,
        }
    }
}

impl ServerAccess {
    /// A server builder with TLS and the per-connection limit applied.
    pub fn builder(&self) -> Result<tonic::transport::Server, AccessError> {
        let builder = tonic::transport::Server::builder().max_concurrent_streams(self.max_streams);
        Ok(match &self.tls {
            Some(tls) => builder.tls_config(tls.clone())?,
            None => builder,
        })
    }
}

impl ServerArgs {
    /// Checks the settings against the address the server will listen on.
    pub fn resolve(&self, listen: SocketAddr) -> Result<ServerAccess, AccessError> {
        let tls = match (&self.tls_cert, &self.tls_key) {
            (Some(cert), Some(key)) => Some(ServerTlsConfig::new().identity(Identity::from_pem(
                read("--tls-cert", cert)?,
                read("--tls-key", key)?,
            ))),
            (None, None) => None,
            _ => return Err(AccessError::HalfTls),
        };
        let token = self
            .client
            .token_file
            .as_deref()
            .map(read_token)
            .transpose()?;
        if !listen.ip().is_loopback() {
            if self.insecure_remote {
                tracing::warn!(%listen, tls = tls.is_some(), token = token.is_some(), "serving a non-loopback address as --insecure-remote allows");
            } else if tls.is_none() || token.is_none() {
                return Err(AccessError::RemoteWithoutProtection { addr: listen });
            }
        }
        Ok(ServerAccess {
            tls,
            token: RequireToken(token),
            max_streams: self.max_streams_per_connection,
        })
    }
}

impl ClientArgs {
    /// A lazily connecting channel to `addr` (TLS for https://) and the interceptor that
    /// adds the token to every call.
    pub fn connect_lazy(&self, addr: &str) -> Result<(Channel, SendToken), AccessError> {
        let mut endpoint =
            Endpoint::from_shared(addr.to_owned()).map_err(|_| AccessError::BadAddress {
                addr: addr.to_owned(),
            })?;
        if addr.starts_with("https://") {
            let ca = self.tls_ca.as_deref().ok_or_else(|| AccessError::NoCa {
                addr: addr.to_owned(),
            })?;
            endpoint = endpoint.tls_config(
                ClientTlsConfig::new().ca_certificate(Certificate::from_pem(read("--tls-ca", ca)?)),
            )?;
        }
        let token = self.token_file.as_deref().map(read_token).transpose()?;
        Ok((endpoint.tcp_nodelay(true).connect_lazy(), SendToken(token)))
    }
}

/// Server side: refuses calls without the token (none set: lets everything through).
#[derive(Debug, Clone, Default)]
pub struct RequireToken(Option<Arc<str>>);

impl Interceptor for RequireToken {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        let Some(token) = &self.0 else {
            return Ok(request);
        };
        let sent = request
            .metadata()
            .get("authorization")
            .and_then(|v| v.to_str().ok())
            .and_then(|v| v.strip_prefix("Bearer "));
        match sent {
            Some(sent) if constant_time_eq(sent.as_bytes(), token.as_bytes()) => Ok(request),
            Some(_) => Err(Status::unauthenticated(
                "authorization: wrong token (check the client's --token-file)",
            )),
            None => Err(Status::unauthenticated(
                "authorization: missing; send `authorization: Bearer <token>` (the client's --token-file)",
            )),
        }
    }
}

/// Client side: adds the token to every call (none set: adds nothing).
#[derive(Debug, Clone, Default)]
pub struct SendToken(Option<Arc<str>>);

impl Interceptor for SendToken {
    fn call(&mut self, mut request: Request<()>) -> Result<Request<()>, Status> {
        if let Some(token) = &self.0 {
            // read_token admits only visible ASCII, which is always a valid header value.
            let value = MetadataValue::try_from(format!("Bearer {token}"))
                .map_err(|_| Status::internal("token is not a header value"))?;
            request.metadata_mut().insert("authorization", value);
        }
        Ok(request)
    }
}

/// A client channel that sends the token with every call.
pub type Authed = tonic::service::interceptor::InterceptedService<Channel, SendToken>;

/// Why a server stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error(transparent)]
    Access(#[from] AccessError),
    #[error("gRPC server: {0}")]
    Transport(#[from] tonic::transport::Error),
}

/// Compares without stopping at the first difference, so timing does not leak the token.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
