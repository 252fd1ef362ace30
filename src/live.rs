//! The live view (`--live [ADDR]`): the run served to the Foxglove app as it flies, through the
//! `foxglove` crate's WebSocket server (Foxglove's "Foxglove WebSocket" connection).
//!
//! It carries the log's channels and messages, byte for byte: the recorder's writing thread
//! encodes each message once and hands it to the log file and to this server. No loop waits for
//! it. The server runs on one tokio worker thread in SCHED_IDLE; each client has its own queue
//! of [`CLIENT_BACKLOG`] messages, and a client that falls behind loses its oldest (the
//! crate's rule; it does not count them), never the run's time.

use crate::log_codec::CodecError;
use std::net::SocketAddr;
use std::sync::{Arc, Condvar, Mutex};
use thiserror::Error;

/// Where `--live` serves when given no address: Foxglove's default.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8765";

/// Messages the server queues for each client before it drops the client's oldest: about 2 s
/// of a triangle's samples.
pub const CLIENT_BACKLOG: usize = 4096;

/// How long a stopping server gives its clients to take their close.
const STOP_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// Why the live view could not start.
#[derive(Debug, Error)]
pub enum LiveError {
    /// Its thread could not be made.
    #[error("live view: cannot start its thread: {0}")]
    Thread(#[source] std::io::Error),
    /// The server could not listen (the address is taken, or not this machine's).
    #[error("live view: cannot serve on {addr}: {detail}")]
    Serve {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        detail: String,
    },
    /// A channel could not be made.
    #[error("live view: channel {topic}: {detail}")]
    Channel {
        /// Its topic.
        topic: String,
        /// Why.
        detail: String,
    },
    /// A schema the channels need.
    #[error("live view: {0}")]
    Schema(#[from] CodecError),
}

/// One channel of the log and the live view.
#[derive(Debug, Clone)]
pub struct ChannelSpec {
    /// Its topic.
    pub topic: String,
    /// Its schema's name.
    pub schema_name: String,
    /// `protobuf` or `jsonschema`.
    pub schema_encoding: &'static str,
    /// The schema (a `FileDescriptorSet`, or a JSON Schema).
    pub schema_data: Vec<u8>,
    /// `protobuf` or `json`.
    pub message_encoding: &'static str,
}

/// Whether a client has subscribed yet, for [`LiveServer::wait_for_client`].
#[derive(Debug, Default)]
struct Subscribed {
    any: Mutex<bool>,
    changed: Condvar,
}

impl foxglove::websocket::ServerListener for Subscribed {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        _channel: foxglove::websocket::ChannelView,
    ) {
        let mut any = self
            .any
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        *any = true;
        self.changed.notify_all();
    }
}

/// Waits for the live view's first subscription ([`LiveServer::waiter`]).
#[derive(Debug, Clone)]
pub struct LiveWaiter(Arc<Subscribed>);

impl LiveWaiter {
    /// Blocks until a client has subscribed to a channel.
    pub fn wait(&self) {
        let s = &self.0;
        let mut any = s
            .any
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        while !*any {
            any = s
                .changed
                .wait(any)
                .unwrap_or_else(std::sync::PoisonError::into_inner);
        }
    }
}

/// The live view's server, serving a run's channels.
pub struct LiveServer {
    addr: SocketAddr,
    channels: Vec<Arc<foxglove::RawChannel>>,
    subscribed: Arc<Subscribed>,
    server: Option<foxglove::WebSocketServerHandle>,
    /// Kept for the channels' and the server's lifetime.
    _context: Arc<foxglove::Context>,
    runtime: Option<tokio::runtime::Runtime>,
}

impl std::fmt::Debug for LiveServer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LiveServer")
            .field("addr", &self.addr)
            .field("channels", &self.channels.len())
            .finish()
    }
}

impl LiveServer {
    /// Starts serving `channels` on `addr` (port 0: one the system picks, see
    /// [`LiveServer::addr`]).
    pub fn start(addr: SocketAddr, channels: &[ChannelSpec]) -> Result<Self, LiveError> {
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("live view")
            .on_thread_start(|| {
                // Refused, the server runs at normal priority: nothing to report.
                let _ = runtime::process::set_scheduler(runtime::process::Policy::Idle);
            })
            .enable_all()
            .build()
            .map_err(LiveError::Thread)?;
        let context = foxglove::Context::new();
        let subscribed = Arc::new(Subscribed::default());
        let server = foxglove::WebSocketServer::new()
            .name("formation")
            .context(&context)
            .bind(addr.ip().to_string(), addr.port())
            .message_backlog_size(CLIENT_BACKLOG)
            .listener(subscribed.clone())
            .tokio_runtime(runtime.handle())
            .start_blocking()
            .map_err(|e| LiveError::Serve {
                addr,
                detail: e.to_string(),
            })?;
        let bound = SocketAddr::new(addr.ip(), server.port());
        let channels = channels
            .iter()
            .map(|c| {
                context
                    .channel_builder(c.topic.clone())
                    .message_encoding(c.message_encoding)
                    .schema(foxglove::Schema::new(
                        c.schema_name.clone(),
                        c.schema_encoding,
                        c.schema_data.clone(),
                    ))
                    .build_raw()
                    .map_err(|e| LiveError::Channel {
                        topic: c.topic.clone(),
                        detail: e.to_string(),
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            addr: bound,
            channels,
            subscribed,
            server: Some(server),
            _context: context,
            runtime: Some(runtime),
        })
    }

    /// The address it serves on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// What waits for the first client's subscription, from another thread.
    pub fn waiter(&self) -> LiveWaiter {
        LiveWaiter(self.subscribed.clone())
    }

    /// Hands message `bytes` of channel `channel` (its index in the channels it was started
    /// with), at log time `log_time_ns`, to every client subscribed to it. Never blocks.
    pub fn publish(&mut self, channel: usize, log_time_ns: u64, bytes: &[u8]) {
        if let Some(c) = self.channels.get(channel) {
            c.log_with_meta(bytes, foxglove::PartialMetadata::with_log_time(log_time_ns));
        }
    }

    /// Stops serving: closes every client's connection and the server's thread.
    pub fn stop(mut self) {
        self.shut_down();
    }

    fn shut_down(&mut self) {
        if let (Some(server), Some(rt)) = (self.server.take(), self.runtime.as_ref()) {
            // Each client is told the server stopped; one that does not read has its
            // connection dropped after the grace.
            let stopping = server.stop();
            let _ = rt.block_on(async { tokio::time::timeout(STOP_GRACE, stopping.wait()).await });
        }
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_timeout(STOP_GRACE);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shut_down();
    }
}
