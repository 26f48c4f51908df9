//! What the load examples share: a real `replay serve` on a free loopback port.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use ker_proto::v1::replay_service_client::ReplayServiceClient;

/// A `replay serve` child process, killed however the example ends.
pub struct Serve {
    child: Child,
    /// `http://127.0.0.1:PORT`.
    pub addr: String,
}

impl Serve {
    /// Starts `bin serve` on a free loopback port with the rate limiter off and `args`
    /// after, and waits (up to 20 s) until it answers.
    pub async fn start(bin: &str, args: &[String]) -> Result<Self> {
        let port = std::net::TcpListener::bind("127.0.0.1:0")?
            .local_addr()?
            .port();
        let listen = format!("127.0.0.1:{port}");
        let child = Command::new(bin)
            .args(["serve", "--listen", &listen, "--samples-per-insert", "0"])
            .args(args)
            .stderr(Stdio::null())
            .spawn()
            .with_context(|| {
                format!(
                    "cannot start {bin} (build it with `cargo build --release`, or pass --replay-bin)"
                )
            })?;
        let serve = Self {
            child,
            addr: format!("http://{listen}"),
        };
        let deadline = Instant::now() + Duration::from_secs(20);
        while ReplayServiceClient::connect(serve.addr.clone())
            .await
            .is_err()
        {
            anyhow::ensure!(
                Instant::now() < deadline,
                "the server did not come up on {listen}"
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        Ok(serve)
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for Serve {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
