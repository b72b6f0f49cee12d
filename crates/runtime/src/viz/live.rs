//! The live view: a small server speaking the Foxglove WebSocket protocol (subprotocol
//! `foxglove.websocket.v1`) that streams the [`super::Channel`]s while the loop runs.
//!
//! ## The loop's side never waits
//! The loop hands each frame to a [`LiveSink`] exactly as it hands it to the recorder: a copy
//! into a preallocated [`FrameQueue`] (no allocation, no contended lock, no I/O). A frame that
//! finds the queue full is dropped and counted ([`LiveStats::frames_dropped`]); the loop never
//! waits for the live view, even on a virtual clock.
//!
//! ## The server's side
//! One thread (`reprise-live`) runs a single-threaded tokio runtime. Every 2 ms it drains the
//! queue through a [`FrameEncoder`] in live mode: events become `/log` and `/reprise/events`
//! messages for every frame it sees; every other channel is decimated to
//! [`LiveOptions::rate_hz`] of loop time (30 Hz by default). Each client has a bounded queue of
//! outgoing messages ([`LiveOptions::client_queue`]); a message that finds it full is dropped and
//! counted ([`LiveStats::messages_dropped`]), so a slow viewer loses messages, never slows the
//! others or the loop.
//!
//! ## Protocol
//! On connect the server sends `serverInfo` (no optional capabilities) and one `advertise` with
//! every channel (`json` encoding, `jsonschema` schemas). It honours `subscribe` and
//! `unsubscribe`, and sends each message as a binary `messageData` frame: opcode `0x01`, the
//! subscription id (u32 LE), the log time (u64 LE, ns), the JSON payload. A client that does not
//! offer the subprotocol is refused during the handshake.
//!
//! ## Addresses
//! The server listens on loopback by default ([`LiveOptions::DEFAULT_ADDR`]); any other address
//! is refused unless [`LiveOptions::allow_remote`] is set (the protocol has no authentication).

use super::channels::Channel;
use super::encode::{FrameEncoder, Message, VizOptions};
use super::VizError;
use crate::frame_queue::FrameQueue;
use crate::log::{Frame, LogHeader};
use futures_util::{SinkExt, StreamExt};
use reprise_learn::Skill;
use serde::Serialize;
use serde_json::json;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::{mpsc, watch};
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http::{self, HeaderValue};
use tokio_tungstenite::tungstenite::Message as WsMessage;

/// The WebSocket subprotocol served.
pub const SUBPROTOCOL: &str = "foxglove.websocket.v1";

/// Binary opcode of a `messageData` frame.
pub const OP_MESSAGE_DATA: u8 = 0x01;

/// How often the server drains the loop's queue.
const PUMP_INTERVAL: Duration = Duration::from_millis(2);

/// Live view settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveOptions {
    /// Where to listen.
    pub addr: SocketAddr,
    /// Accept an address other than loopback.
    pub allow_remote: bool,
    /// Rate of the decimated channels, Hz of loop time (default 30).
    pub rate_hz: f64,
    /// Frames queued between the loop and the server (default 2048: 2 s at 1 kHz).
    pub queue_frames: usize,
    /// Messages queued for each client (default 512).
    pub client_queue: usize,
}

impl Default for LiveOptions {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 8765)),
            allow_remote: false,
            rate_hz: 30.0,
            queue_frames: 2048,
            client_queue: 512,
        }
    }
}

impl LiveOptions {
    /// The default address, the one Foxglove suggests for a WebSocket connection.
    pub const DEFAULT_ADDR: &'static str = "127.0.0.1:8765";

    /// Options listening on `addr` (`HOST:PORT`; port 0 picks a free one).
    pub fn at(addr: &str) -> Result<Self, VizError> {
        let addr: SocketAddr = addr.parse().map_err(|e| {
            VizError::Address(format!(
                "`{addr}` is not HOST:PORT with a numeric host ({e})"
            ))
        })?;
        Ok(Self {
            addr,
            ..Self::default()
        })
    }

    /// Check the figures and the address.
    pub fn validate(&self) -> Result<(), VizError> {
        if !self.addr.ip().is_loopback() && !self.allow_remote {
            return Err(VizError::Address(format!(
                "{} is not a loopback address; the live view has no authentication, so it \
                 listens elsewhere only when allowed explicitly (--live-allow-remote)",
                self.addr
            )));
        }
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(VizError::Option(format!(
                "live rate_hz = {} must be in (0, 1000]",
                self.rate_hz
            )));
        }
        if self.queue_frames < 2 || self.client_queue < 1 {
            return Err(VizError::Option(
                "live queue_frames must be at least 2 and client_queue at least 1".into(),
            ));
        }
        Ok(())
    }
}

/// A handle on a running live server that makes [`LiveSink`]s and changes the skill followed.
/// Sessions run one after another may each take a sink; only one may push at a time.
#[derive(Debug, Clone)]
pub struct LiveTap {
    queue: Arc<FrameQueue>,
    skill: Arc<Mutex<Option<Option<Skill>>>>,
}

impl PartialEq for LiveTap {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.queue, &other.queue)
    }
}

impl LiveTap {
    /// A sink for the next loop.
    pub fn sink(&self) -> LiveSink {
        LiveSink {
            queue: self.queue.clone(),
        }
    }

    /// Follow `skill` (its phase and predicted path) from the next frames on.
    pub fn set_skill(&self, skill: Option<&Skill>) {
        if let Ok(mut g) = self.skill.lock() {
            *g = Some(skill.cloned());
        }
    }
}

/// The loop's end of the live view.
#[derive(Debug)]
pub struct LiveSink {
    queue: Arc<FrameQueue>,
}

impl LiveSink {
    /// Queue a copy of `f`; `false` (counted) when the queue is full or the server is gone.
    /// Never waits, never allocates.
    pub fn push(&mut self, f: &Frame) -> bool {
        self.queue.try_push(f)
    }

    /// Frames dropped so far.
    pub fn dropped(&self) -> u64 {
        self.queue.dropped()
    }
}

/// What the live server has done so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct LiveStats {
    /// Clients connected now.
    pub clients: u64,
    /// Clients that completed the handshake since the start.
    pub clients_total: u64,
    /// Frames taken from the loop's queue.
    pub frames_received: u64,
    /// Frames the loop could not queue (the server fell behind).
    pub frames_dropped: u64,
    /// Messages queued to clients.
    pub messages_queued: u64,
    /// Messages dropped because a client's queue was full (a slow viewer).
    pub messages_dropped: u64,
}

#[derive(Debug, Default)]
struct Counters {
    clients: AtomicU64,
    clients_total: AtomicU64,
    frames_received: AtomicU64,
    messages_queued: AtomicU64,
    messages_dropped: AtomicU64,
}

type Subscriptions = Arc<Mutex<HashMap<u16, u32>>>;

struct Client {
    id: u64,
    subs: Subscriptions,
    tx: mpsc::Sender<WsMessage>,
}

#[derive(Default)]
struct Registry {
    next_id: u64,
    clients: Vec<Client>,
}

/// A running live server.
#[derive(Debug)]
pub struct LiveServer {
    addr: SocketAddr,
    tap: LiveTap,
    queue: Arc<FrameQueue>,
    counters: Arc<Counters>,
    stop: Option<watch::Sender<bool>>,
    handle: Option<std::thread::JoinHandle<()>>,
}

/// The `serverInfo` and `advertise` texts sent to every new client.
fn hello(header: &LogHeader) -> (String, String) {
    let info = json!({
        "op": "serverInfo",
        "name": format!("reprise ({})", header.software),
        "capabilities": [],
        "supportedEncodings": [],
        "metadata": {"rate_hz": header.rate_hz.to_string(), "clock": header.clock},
        "sessionId": format!("{}-{}", std::process::id(),
            LogHeader::now_unix_ns().unwrap_or(0)),
    });
    let channels: Vec<_> = Channel::ALL
        .iter()
        .map(|c| {
            let s = c.spec();
            json!({"id": c.id(), "topic": s.topic, "encoding": "json",
                "schemaName": s.schema_name, "schema": c.schema().to_string(),
                "schemaEncoding": "jsonschema"})
        })
        .collect();
    let advertise = json!({"op": "advertise", "channels": channels});
    (info.to_string(), advertise.to_string())
}

impl LiveServer {
    /// Listen on `opts.addr` (checked first) and start the server thread for frames of a loop
    /// recording under `header`. The sink goes to the loop
    /// ([`crate::control_loop::ControlLoop::with_live`]).
    pub fn start(
        header: &LogHeader,
        viz: VizOptions,
        opts: &LiveOptions,
    ) -> Result<(LiveServer, LiveSink), VizError> {
        opts.validate()?;
        let viz = VizOptions {
            scene_rate_hz: opts.rate_hz,
            raw_every_frame: false,
            ..viz
        };
        let mut encoder = FrameEncoder::new(header, viz)?;
        let listener = std::net::TcpListener::bind(opts.addr)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let queue = Arc::new(FrameQueue::new(opts.queue_frames));
        let counters = Arc::new(Counters::default());
        let (stop_tx, stop_rx) = watch::channel(false);
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .enable_time()
            .build()?;
        let tap = LiveTap {
            queue: queue.clone(),
            skill: Arc::default(),
        };
        let (q, c, client_queue) = (queue.clone(), counters.clone(), opts.client_queue);
        let new_skill = tap.skill.clone();
        let hello = Arc::new(hello(header));
        let handle = std::thread::Builder::new()
            .name("reprise-live".into())
            .spawn(move || {
                runtime.block_on(async move {
                    let listener = match tokio::net::TcpListener::from_std(listener) {
                        Ok(l) => l,
                        Err(e) => {
                            tracing::error!("live view: cannot listen: {e}");
                            q.close_consumer();
                            return;
                        }
                    };
                    let registry = Arc::new(Mutex::new(Registry::default()));
                    let accept = accept_loop(
                        listener,
                        registry.clone(),
                        c.clone(),
                        hello,
                        client_queue,
                        stop_rx.clone(),
                    );
                    let pump = pump_loop(&q, &mut encoder, &new_skill, &registry, &c);
                    let mut stop_rx = stop_rx;
                    tokio::select! {
                        _ = accept => {}
                        _ = pump => {}
                        _ = stop_rx.wait_for(|s| *s) => {}
                    }
                    q.close_consumer();
                });
                runtime.shutdown_timeout(Duration::from_millis(200));
            })?;
        Ok((
            LiveServer {
                addr,
                tap,
                queue: queue.clone(),
                counters,
                stop: Some(stop_tx),
                handle: Some(handle),
            },
            LiveSink { queue },
        ))
    }

    /// A handle that makes sinks for later loops and sets the skill followed.
    pub fn tap(&self) -> LiveTap {
        self.tap.clone()
    }

    /// The address listened on (with the port chosen when 0 was asked for).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    /// Counters so far.
    pub fn stats(&self) -> LiveStats {
        let c = &self.counters;
        LiveStats {
            clients: c.clients.load(Ordering::Acquire),
            clients_total: c.clients_total.load(Ordering::Acquire),
            frames_received: c.frames_received.load(Ordering::Acquire),
            frames_dropped: self.queue.dropped(),
            messages_queued: c.messages_queued.load(Ordering::Acquire),
            messages_dropped: c.messages_dropped.load(Ordering::Acquire),
        }
    }

    /// Close every connection, stop the thread, and return the final counters.
    pub fn stop(mut self) -> LiveStats {
        self.shutdown();
        self.stats()
    }

    fn shutdown(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(true);
        }
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        self.shutdown();
    }
}

async fn pump_loop(
    q: &FrameQueue,
    encoder: &mut FrameEncoder,
    new_skill: &Mutex<Option<Option<Skill>>>,
    registry: &Mutex<Registry>,
    c: &Counters,
) {
    let mut tick = tokio::time::interval(PUMP_INTERVAL);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut frame = Frame::default();
    let mut msgs: Vec<Message> = Vec::new();
    loop {
        tick.tick().await;
        msgs.clear();
        let change = new_skill.lock().ok().and_then(|mut g| g.take());
        if let Some(skill) = change {
            if let Err(e) = encoder.set_skill(skill.as_ref()) {
                tracing::warn!("live view: {e}");
            }
        }
        while q.pop_into(&mut frame) {
            c.frames_received.fetch_add(1, Ordering::AcqRel);
            if let Err(e) = encoder.encode(&frame, &mut msgs) {
                tracing::warn!("live view: {e}");
            }
        }
        if msgs.is_empty() {
            continue;
        }
        let Ok(reg) = registry.lock() else { return };
        for client in &reg.clients {
            let subs = match client.subs.lock() {
                Ok(s) => s.clone(),
                Err(_) => continue,
            };
            if subs.is_empty() {
                continue;
            }
            for m in &msgs {
                let Some(&sub) = subs.get(&m.channel.id()) else {
                    continue;
                };
                let mut b = Vec::with_capacity(13 + m.data.len());
                b.push(OP_MESSAGE_DATA);
                b.extend_from_slice(&sub.to_le_bytes());
                b.extend_from_slice(&m.log_time_ns.to_le_bytes());
                b.extend_from_slice(&m.data);
                match client.tx.try_send(WsMessage::binary(b)) {
                    Ok(()) => c.messages_queued.fetch_add(1, Ordering::AcqRel),
                    Err(mpsc::error::TrySendError::Full(_)) => {
                        c.messages_dropped.fetch_add(1, Ordering::AcqRel)
                    }
                    Err(mpsc::error::TrySendError::Closed(_)) => 0,
                };
            }
        }
    }
}

async fn accept_loop(
    listener: tokio::net::TcpListener,
    registry: Arc<Mutex<Registry>>,
    c: Arc<Counters>,
    hello: Arc<(String, String)>,
    client_queue: usize,
    stop: watch::Receiver<bool>,
) {
    loop {
        let Ok((stream, peer)) = listener.accept().await else {
            tokio::time::sleep(Duration::from_millis(10)).await;
            continue;
        };
        let (registry, c, hello, stop) = (registry.clone(), c.clone(), hello.clone(), stop.clone());
        tokio::spawn(async move {
            if let Err(e) = serve_client(stream, &registry, &c, &hello, client_queue, stop).await {
                tracing::debug!("live view: client {peer}: {e}");
            }
        });
    }
}

/// Picks the Foxglove subprotocol, or refuses a client that does not offer it.
#[allow(clippy::result_large_err)] // the handshake callback's signature is tungstenite's
fn pick_subprotocol(req: &Request, mut resp: Response) -> Result<Response, ErrorResponse> {
    let offered = req
        .headers()
        .get_all(http::header::SEC_WEBSOCKET_PROTOCOL)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim() == SUBPROTOCOL);
    if !offered {
        let mut refusal = ErrorResponse::new(Some(format!(
            "this server speaks the WebSocket subprotocol {SUBPROTOCOL} only"
        )));
        *refusal.status_mut() = http::StatusCode::BAD_REQUEST;
        return Err(refusal);
    }
    resp.headers_mut().insert(
        http::header::SEC_WEBSOCKET_PROTOCOL,
        HeaderValue::from_static(SUBPROTOCOL),
    );
    Ok(resp)
}

/// Apply a client's text message to its subscriptions; a status text to send back if it was
/// not understood.
fn handle_request(text: &str, subs: &Subscriptions) -> Option<String> {
    let status = |m: String| Some(json!({"op": "status", "level": 1, "message": m}).to_string());
    let Ok(v) = serde_json::from_str::<serde_json::Value>(text) else {
        return status("a text message that is not JSON was ignored".into());
    };
    let Ok(mut subs) = subs.lock() else {
        return None;
    };
    match v.get("op").and_then(|o| o.as_str()) {
        Some("subscribe") => {
            let list = v.get("subscriptions").and_then(|s| s.as_array());
            for s in list.into_iter().flatten() {
                let id = s.get("id").and_then(|i| i.as_u64());
                let ch = s.get("channelId").and_then(|i| i.as_u64());
                match (
                    id.and_then(|i| u32::try_from(i).ok()),
                    ch.and_then(Channel::from_id),
                ) {
                    (Some(id), Some(ch)) => {
                        subs.insert(ch.id(), id);
                    }
                    _ => return status(format!("subscription {s} was ignored (unknown channel)")),
                }
            }
            None
        }
        Some("unsubscribe") => {
            let ids: Vec<u64> = v
                .get("subscriptionIds")
                .and_then(|s| s.as_array())
                .map(|a| a.iter().filter_map(|i| i.as_u64()).collect())
                .unwrap_or_default();
            subs.retain(|_, sub| !ids.contains(&u64::from(*sub)));
            None
        }
        Some(op) => status(format!("operation `{op}` is not supported by this server")),
        None => status("a message without `op` was ignored".into()),
    }
}

async fn serve_client(
    stream: tokio::net::TcpStream,
    registry: &Mutex<Registry>,
    c: &Counters,
    hello: &(String, String),
    client_queue: usize,
    mut stop: watch::Receiver<bool>,
) -> Result<(), tokio_tungstenite::tungstenite::Error> {
    let _ = stream.set_nodelay(true);
    let ws = tokio_tungstenite::accept_hdr_async(stream, pick_subprotocol).await?;
    let (mut sink, mut incoming) = ws.split();
    sink.send(WsMessage::text(hello.0.clone())).await?;
    sink.send(WsMessage::text(hello.1.clone())).await?;
    let (tx, mut rx) = mpsc::channel::<WsMessage>(client_queue);
    let subs: Subscriptions = Arc::default();
    let id = {
        let Ok(mut reg) = registry.lock() else {
            return Ok(());
        };
        reg.next_id += 1;
        let id = reg.next_id;
        reg.clients.push(Client {
            id,
            subs: subs.clone(),
            tx: tx.clone(),
        });
        id
    };
    c.clients.fetch_add(1, Ordering::AcqRel);
    c.clients_total.fetch_add(1, Ordering::AcqRel);
    let result = loop {
        tokio::select! {
            m = incoming.next() => match m {
                Some(Ok(WsMessage::Text(t))) => {
                    if let Some(reply) = handle_request(t.as_str(), &subs) {
                        let _ = tx.try_send(WsMessage::text(reply));
                    }
                }
                Some(Ok(WsMessage::Close(_))) | None => break Ok(()),
                Some(Ok(_)) => {}
                Some(Err(e)) => break Err(e),
            },
            out = rx.recv() => match out {
                Some(m) => {
                    if let Err(e) = sink.send(m).await {
                        break Err(e);
                    }
                }
                None => break Ok(()),
            },
            _ = stop.changed() => {
                let _ = sink.close().await;
                break Ok(());
            }
        }
    };
    if let Ok(mut reg) = registry.lock() {
        reg.clients.retain(|cl| cl.id != id);
    }
    c.clients.fetch_sub(1, Ordering::AcqRel);
    result
}
