//! The live view over a real WebSocket on loopback: the handshake picks the Foxglove
//! subprotocol, the server advertises every channel, a subscriber receives `messageData`
//! frames, and a client that never reads does not slow the loop (its statistics say so).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use futures_util::{SinkExt, StreamExt};
use reprise_hal::DeviceInfo;
use reprise_runtime::clock::MonotonicClock;
use reprise_runtime::config::LoopConfig;
use reprise_runtime::fake::fake_pair;
use reprise_runtime::log::{Frame, LogHeader};
use reprise_runtime::viz::live::{OP_MESSAGE_DATA, SUBPROTOCOL};
use reprise_runtime::viz::{Channel, LiveOptions, LiveServer, VizOptions};
use reprise_runtime::{
    ControlLoop, Event, Events, Mode, RunLimit, TickHandler, TickInput, TickOutput,
};
use serde_json::{json, Value};
use std::net::SocketAddr;
use std::time::Duration;
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;

fn header() -> LogHeader {
    LogHeader::new(
        DeviceInfo::phantom_omni("m", "fake"),
        DeviceInfo::phantom_premium_15a("s", "fake"),
        1000.0,
        "sleep",
    )
}

fn loopback(rate_hz: f64, client_queue: usize) -> LiveOptions {
    LiveOptions {
        rate_hz,
        client_queue,
        ..LiveOptions::at("127.0.0.1:0").unwrap()
    }
}

type Ws = tokio_tungstenite::WebSocketStream<tokio::net::TcpStream>;

async fn connect(addr: SocketAddr, subprotocol: Option<&str>) -> Result<Ws, String> {
    let mut req = format!("ws://{addr}/").into_client_request().unwrap();
    if let Some(p) = subprotocol {
        req.headers_mut()
            .insert("Sec-WebSocket-Protocol", HeaderValue::from_str(p).unwrap());
    }
    let tcp = tokio::net::TcpStream::connect(addr).await.unwrap();
    let (ws, resp) = tokio_tungstenite::client_async(req, tcp)
        .await
        .map_err(|e| e.to_string())?;
    assert_eq!(
        resp.headers().get("Sec-WebSocket-Protocol").unwrap(),
        SUBPROTOCOL
    );
    Ok(ws)
}

async fn next_text(ws: &mut Ws) -> Value {
    loop {
        match tokio::time::timeout(Duration::from_secs(5), ws.next()).await {
            Ok(Some(Ok(Message::Text(t)))) => return serde_json::from_str(t.as_str()).unwrap(),
            Ok(Some(Ok(_))) => continue,
            other => panic!("no text message: {other:?}"),
        }
    }
}

/// Connect, read serverInfo and advertise, subscribe to `topics` (subscription ids 100, 101, ..).
async fn subscriber(addr: SocketAddr, topics: &[Channel]) -> (Ws, Vec<Value>) {
    let mut ws = connect(addr, Some(SUBPROTOCOL)).await.unwrap();
    let info = next_text(&mut ws).await;
    assert_eq!(info["op"], "serverInfo");
    let adv = next_text(&mut ws).await;
    assert_eq!(adv["op"], "advertise");
    let channels = adv["channels"].as_array().unwrap().clone();
    let subs: Vec<Value> = topics
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let ch = channels
                .iter()
                .find(|ch| ch["topic"] == c.spec().topic)
                .unwrap();
            json!({"id": 100 + i, "channelId": ch["id"]})
        })
        .collect();
    ws.send(Message::text(
        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
    ))
    .await
    .unwrap();
    (ws, channels)
}

#[tokio::test(flavor = "current_thread")]
async fn a_subscriber_is_advertised_every_channel_and_receives_message_data() {
    let (server, mut sink) =
        LiveServer::start(&header(), VizOptions::default(), &loopback(100.0, 64)).unwrap();
    let addr = server.local_addr();
    assert!(addr.ip().is_loopback());
    let (mut ws, channels) = subscriber(addr, &[Channel::Slave, Channel::Log]).await;
    assert_eq!(channels.len(), Channel::ALL.len());
    for (ch, c) in channels.iter().zip(Channel::ALL) {
        assert_eq!(ch["id"], c.id());
        assert_eq!(ch["topic"], c.spec().topic);
        assert_eq!(ch["schemaName"], c.spec().schema_name);
        assert_eq!(ch["encoding"], "json");
        assert_eq!(ch["schemaEncoding"], "jsonschema");
        let _: Value = serde_json::from_str(ch["schema"].as_str().unwrap()).unwrap();
    }
    // The server may not have applied the subscription yet: feed frames until messages come.
    let mut slave_ticks = Vec::new();
    let mut logs = 0;
    let mut tick = 0u64;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(10);
    while (slave_ticks.len() < 5 || logs == 0) && tokio::time::Instant::now() < deadline {
        for _ in 0..50 {
            let mut f = Frame {
                tick,
                time_ns: tick * 1_000_000,
                mode: Mode::TeleopEngaged,
                ..Frame::default()
            };
            if tick.is_multiple_of(100) {
                f.events.push(Event::TakeStarted);
            }
            assert!(sink.push(&f));
            tick += 1;
        }
        while let Ok(Some(Ok(m))) = tokio::time::timeout(Duration::from_millis(20), ws.next()).await
        {
            let Message::Binary(b) = m else { continue };
            assert_eq!(b[0], OP_MESSAGE_DATA);
            let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
            let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
            let v: Value = serde_json::from_slice(&b[13..]).unwrap();
            match sub {
                100 => {
                    assert_eq!(v["time_ns"].as_u64().unwrap(), log_time);
                    slave_ticks.push(v["tick"].as_u64().unwrap());
                }
                101 => {
                    assert_eq!(v["message"], "take started");
                    logs += 1;
                }
                other => panic!("message for subscription {other}, never asked for"),
            }
        }
    }
    assert!(slave_ticks.len() >= 5, "slave messages: {slave_ticks:?}");
    assert!(logs > 0);
    // Decimated to 100 Hz of loop time: consecutive slave messages 10 ticks apart.
    for w in slave_ticks.windows(2) {
        assert_eq!(w[1] - w[0], 10, "{slave_ticks:?}");
    }
    // Unsubscribing stops the stream.
    ws.send(Message::text(
        json!({"op": "unsubscribe", "subscriptionIds": [100, 101]}).to_string(),
    ))
    .await
    .unwrap();
    tokio::time::sleep(Duration::from_millis(50)).await;
    while let Ok(Some(_)) = tokio::time::timeout(Duration::from_millis(50), ws.next()).await {}
    let before = server.stats().messages_queued;
    for k in 0..200 {
        sink.push(&Frame {
            tick: tick + k,
            time_ns: (tick + k) * 1_000_000,
            ..Frame::default()
        });
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    assert_eq!(server.stats().messages_queued, before);
    let stats = server.stop();
    assert_eq!(stats.clients_total, 1);
    assert_eq!(stats.frames_dropped, 0);
}

#[tokio::test(flavor = "current_thread")]
async fn a_client_without_the_foxglove_subprotocol_is_refused() {
    let (server, _sink) =
        LiveServer::start(&header(), VizOptions::default(), &loopback(30.0, 8)).unwrap();
    let err = connect(server.local_addr(), None).await.unwrap_err();
    assert!(err.contains("400"), "{err}");
    let err = connect(server.local_addr(), Some("json"))
        .await
        .unwrap_err();
    assert!(err.contains("400"), "{err}");
    assert_eq!(server.stop().clients_total, 0);
}

#[test]
fn a_non_loopback_address_is_refused_unless_allowed() {
    let mut o = LiveOptions::at("0.0.0.0:0").unwrap();
    let err = LiveServer::start(&header(), VizOptions::default(), &o).unwrap_err();
    assert!(err.to_string().contains("not a loopback address"), "{err}");
    o.allow_remote = true;
    assert!(o.validate().is_ok());
    assert!(
        LiveOptions::at("localhost:8765").is_err(),
        "a name is not resolved"
    );
    let bad_rate = LiveOptions {
        rate_hz: 0.0,
        ..LiveOptions::default()
    };
    assert!(bad_rate.validate().is_err());
}

/// Holds; every tick the same work.
struct Hold;

impl TickHandler for Hold {
    fn tick(&mut self, _: &TickInput, _: &mut Events) -> TickOutput {
        TickOutput::idle(Mode::TeleopEngaged)
    }
}

fn run_loop(live: Option<reprise_runtime::viz::LiveSink>, ticks: u64) -> (u64, u64, Duration) {
    let (m, s) = fake_pair();
    let mut lp = ControlLoop::new(
        m,
        s,
        Hold,
        Box::new(MonotonicClock::new(0)),
        LoopConfig::default(),
    );
    if let Some(l) = live {
        lp = lp.with_live(l);
    }
    let t0 = std::time::Instant::now();
    let stats = lp.run(RunLimit::ticks(ticks));
    let summary = stats.summary();
    (stats.ticks, summary.compute.p99_ns, t0.elapsed())
}

#[test]
fn a_client_that_never_reads_loses_messages_and_the_loop_keeps_its_pace() {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    // Every channel at the loop's rate, a tiny client queue: the client falls behind at once.
    let (server, sink) =
        LiveServer::start(&header(), VizOptions::default(), &loopback(1000.0, 4)).unwrap();
    let addr = server.local_addr();
    let ws = rt.block_on(async {
        let (ws, _) = subscriber(addr, &Channel::ALL).await;
        tokio::time::sleep(Duration::from_millis(100)).await;
        ws
    });
    let ticks = 2_000;
    let (done, compute_p99_ns, wall) = run_loop(Some(sink), ticks);
    let stats = server.stats();
    drop(ws);
    server.stop();
    assert_eq!(done, ticks);
    assert!(stats.clients_total == 1 && stats.frames_received > 0);
    assert!(
        stats.messages_dropped > 0,
        "the client never read, so its queue overflowed: {stats:?}"
    );
    // The tick's own work stays far below a period (a tick that waited on the socket would
    // take milliseconds), and the run took about its nominal 2 s.
    assert!(compute_p99_ns < 500_000, "compute p99 {compute_p99_ns} ns");
    assert!(wall < Duration::from_secs(6), "{wall:?} for {ticks} ticks");
    let (_, baseline_p99_ns, _) = run_loop(None, 500);
    assert!(
        compute_p99_ns < baseline_p99_ns.max(50_000) * 10,
        "with a slow viewer {compute_p99_ns} ns, without {baseline_p99_ns} ns"
    );
}
