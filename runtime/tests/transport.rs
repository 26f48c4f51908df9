//! The servers' connections close without resetting a peer that is still sending.

use std::time::Duration;

use ker_runtime::transport::incoming;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};
use tokio_stream::StreamExt;

/// More than the peer's socket buffers take at once: some of it is still unread, in flight
/// or unsent, when the server closes.
const FLOOD: usize = 4 << 20;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_that_closes_while_its_peer_still_sends_ends_with_a_fin_and_not_a_reset() {
    let listener = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(async move {
        let mut conn = incoming(listener).next().await.unwrap().unwrap();
        // The server's last words, then its close, with the peer's bytes unread.
        conn.write_all(b"last ack").await.unwrap();
        conn.shutdown().await.unwrap();
    });

    let client = TcpStream::connect(addr).await.unwrap();
    let (mut rx, mut tx) = client.into_split();
    let sending = tokio::spawn(async move {
        let chunk = vec![7u8; 64 << 10];
        let mut sent = 0;
        while sent < FLOOD {
            tx.write_all(&chunk).await?;
            sent += chunk.len();
        }
        tx.shutdown().await
    });
    let mut heard = Vec::new();
    let read = tokio::time::timeout(Duration::from_secs(20), rx.read_to_end(&mut heard))
        .await
        .expect("the server closes");
    assert_eq!(
        read.map_err(|e| e.kind()),
        Ok(8),
        "the peer reads the server's last bytes and then its FIN"
    );
    assert_eq!(heard, b"last ack");
    // A reset would fail the writes still under way (broken pipe, connection reset).
    let sent = tokio::time::timeout(Duration::from_secs(20), sending)
        .await
        .expect("the peer's writes end")
        .unwrap();
    assert!(
        sent.is_ok(),
        "the server drained the peer's bytes until it closed: {sent:?}"
    );
    server.await.unwrap();
}
