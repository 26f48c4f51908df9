//! What every gRPC server of the system does with its listener.

use tokio::net::{TcpListener, TcpStream};
use tokio_stream::wrappers::TcpListenerStream;
use tokio_stream::{Stream, StreamExt};

/// Accepted connections with TCP_NODELAY set: small messages (acks, unary replies) must
/// not wait for Nagle's algorithm, or a request–response round trip on loopback takes
/// 40 ms (the peer's delayed ACK).
pub fn incoming(listener: TcpListener) -> impl Stream<Item = std::io::Result<TcpStream>> {
    TcpListenerStream::new(listener).map(|conn| {
        let conn = conn?;
        conn.set_nodelay(true)?;
        Ok(conn)
    })
}
