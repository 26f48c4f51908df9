//! Serves the newest policy (weights + normalisers + version) to the actors over gRPC.

use std::pin::Pin;
use std::sync::Arc;

use ker_proto::v1 as pb;
use ker_runtime::access::{ServeError, ServerAccess};
use pb::policy_service_server::{PolicyService, PolicyServiceServer};
use tokio::net::TcpListener;
use tokio::sync::watch;
use tokio_stream::Stream;
use tokio_util::sync::CancellationToken;
use tonic::service::interceptor::InterceptedService;
use tonic::{Request, Response, Status};

use crate::wiring::PolicySink;

/// The learner's handle for publishing; the service reads from it.
#[derive(Clone)]
pub struct Publisher {
    tx: Arc<watch::Sender<Arc<pb::Policy>>>,
}

impl Default for Publisher {
    fn default() -> Self {
        Self {
            tx: Arc::new(watch::Sender::new(Arc::new(pb::Policy::default()))),
        }
    }
}

impl PolicySink for Publisher {
    fn publish(&self, policy: pb::Policy) {
        self.tx.send_replace(Arc::new(policy));
    }
}

impl Publisher {
    pub fn current(&self) -> Arc<pb::Policy> {
        self.tx.borrow().clone()
    }
}

/// The policy without its weights, for callers that already have this version.
fn header(p: &pb::Policy) -> pb::Policy {
    pb::Policy {
        version: p.version,
        env_id: p.env_id.clone(),
        updates: p.updates,
        max_action: p.max_action,
        ..Default::default()
    }
}

struct Service {
    publisher: Publisher,
    shutdown: CancellationToken,
}

type PolicyStream = Pin<Box<dyn Stream<Item = Result<pb::Policy, Status>> + Send>>;

#[tonic::async_trait]
impl PolicyService for Service {
    type WatchPolicyStream = PolicyStream;

    async fn get_policy(
        &self,
        request: Request<pb::PolicyRequest>,
    ) -> Result<Response<pb::Policy>, Status> {
        let p = self.publisher.current();
        let have = request.into_inner().have_version;
        Ok(Response::new(if have >= p.version {
            header(&p)
        } else {
            (*p).clone()
        }))
    }

    async fn watch_policy(
        &self,
        request: Request<pb::PolicyRequest>,
    ) -> Result<Response<Self::WatchPolicyStream>, Status> {
        let mut have = request.into_inner().have_version;
        let mut rx = self.publisher.tx.subscribe();
        let shutdown = self.shutdown.clone();
        let stream = async_stream(
            move |tx: tokio::sync::mpsc::Sender<Result<pb::Policy, Status>>| async move {
                loop {
                    let p = rx.borrow_and_update().clone();
                    if p.version > have {
                        have = p.version;
                        if tx.send(Ok((*p).clone())).await.is_err() {
                            return;
                        }
                    }
                    tokio::select! {
                        _ = shutdown.cancelled() => return,
                        changed = rx.changed() => if changed.is_err() { return },
                    }
                }
            },
        );
        Ok(Response::new(stream))
    }
}

/// Runs `body` as a task feeding a stream.
fn async_stream<F, Fut>(body: F) -> PolicyStream
where
    F: FnOnce(tokio::sync::mpsc::Sender<Result<pb::Policy, Status>>) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::channel(2);
    tokio::spawn(body(tx));
    Box::pin(tokio_stream::wrappers::ReceiverStream::new(rx))
}

/// Serves the policy (with gRPC health) until `shutdown` is cancelled.
pub async fn serve(
    publisher: Publisher,
    listener: TcpListener,
    access: ServerAccess,
    shutdown: CancellationToken,
) -> Result<(), ServeError> {
    let (health_reporter, health) = tonic_health::server::health_reporter();
    health_reporter
        .set_serving::<PolicyServiceServer<Service>>()
        .await;
    let service = PolicyServiceServer::new(Service {
        publisher,
        shutdown: shutdown.clone(),
    })
    .max_encoding_message_size(64 << 20);
    access
        .builder()?
        .add_service(health)
        .add_service(InterceptedService::new(service, access.token.clone()))
        .serve_with_incoming_shutdown(
            ker_runtime::transport::incoming(listener),
            shutdown.cancelled_owned(),
        )
        .await?;
    Ok(())
}
