//! What every gRPC server of the system does with its listener: accepted connections with
//! TCP_NODELAY set, closed by a lingering close.
//!
//! A server that closes its socket while the peer's bytes still wait unread in it makes
//! the kernel answer with a TCP reset instead of a FIN, and the reset breaks the peer's
//! connection before it may have read what the server wrote last: a client streaming
//! episodes when the replay server stops would miss the final acks of episodes that were
//! stored, and resend those episodes to the next server. So [`Connection`]'s shutdown sends its FIN, then reads and discards whatever the
//! peer still sends until the peer closes too or [`LINGER`] has passed, as HTTP servers'
//! lingering close does.

use std::io;
use std::pin::Pin;
use std::task::{Context, Poll, ready};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::net::{TcpListener, TcpStream};
use tokio::time::{Sleep, sleep};
use tokio_stream::wrappers::TcpListenerStream;
use tokio_stream::{Stream, StreamExt};
use tonic::transport::server::{Connected, TcpConnectInfo};

/// How long a closing connection waits for its peer to close after its own FIN: a peer
/// that answered the GOAWAY closes at once; one that does not is cut off after this.
pub const LINGER: Duration = Duration::from_secs(2);

/// Accepted connections with TCP_NODELAY set (small messages, acks and unary replies, must
/// not wait for Nagle's algorithm, or a request–response round trip on loopback takes
/// 40 ms: the peer's delayed ACK), each closed by a lingering close.
pub fn incoming(listener: TcpListener) -> impl Stream<Item = io::Result<Connection>> {
    TcpListenerStream::new(listener).map(|conn| {
        let conn = conn?;
        conn.set_nodelay(true)?;
        Ok(Connection::new(conn))
    })
}

/// An accepted TCP connection whose shutdown lingers (the module's doc says why).
#[derive(Debug)]
pub struct Connection {
    stream: TcpStream,
    /// Set once our FIN is sent: the time left for the peer to close.
    lingering: Option<Pin<Box<Sleep>>>,
}

impl Connection {
    fn new(stream: TcpStream) -> Self {
        Self {
            stream,
            lingering: None,
        }
    }
}

impl AsyncRead for Connection {
    fn poll_read(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        Pin::new(&mut self.stream).poll_read(cx, buf)
    }
}

impl AsyncWrite for Connection {
    fn poll_write(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.stream).poll_write(cx, buf)
    }

    fn poll_write_vectored(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        Pin::new(&mut self.stream).poll_write_vectored(cx, bufs)
    }

    fn is_write_vectored(&self) -> bool {
        self.stream.is_write_vectored()
    }

    fn poll_flush(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.stream).poll_flush(cx)
    }

    /// Sends the FIN, then drains the peer's bytes until its FIN, an error (a reset: there
    /// is nothing left to protect) or the end of [`LINGER`].
    fn poll_shutdown(mut self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        let this = &mut *self;
        if this.lingering.is_none() {
            ready!(Pin::new(&mut this.stream).poll_shutdown(cx))?;
        }
        let lingering = this
            .lingering
            .get_or_insert_with(|| Box::pin(sleep(LINGER)));
        let mut scratch = [0u8; 8192];
        loop {
            if lingering.as_mut().poll(cx).is_ready() {
                return Poll::Ready(Ok(()));
            }
            let mut buf = ReadBuf::new(&mut scratch);
            match Pin::new(&mut this.stream).poll_read(cx, &mut buf) {
                Poll::Ready(Ok(())) if buf.filled().is_empty() => return Poll::Ready(Ok(())),
                Poll::Ready(Ok(())) => continue,
                Poll::Ready(Err(_)) => return Poll::Ready(Ok(())),
                Poll::Pending => return Poll::Pending,
            }
        }
    }
}

impl Connected for Connection {
    type ConnectInfo = TcpConnectInfo;

    fn connect_info(&self) -> Self::ConnectInfo {
        self.stream.connect_info()
    }
}
