//! A stand-in for a person watching in Foxglove: connects to a live view, subscribes to every
//! channel, reads everything for S seconds and prints what it received.
//!
//! ```text
//! cargo run --release -p reprise-runtime --example live_viewer -- 127.0.0.1:8765 60
//! ```

use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;

#[tokio::main(flavor = "current_thread")]
async fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let addr = args.next().unwrap_or_else(|| "127.0.0.1:8765".into());
    let secs: f64 = args.next().map_or(Ok(10.0), |s| s.parse())?;
    let start = Instant::now();
    // The server may not be up yet: retry for 30 s.
    let tcp = loop {
        match tokio::net::TcpStream::connect(&addr).await {
            Ok(t) => break t,
            Err(e) if start.elapsed() < Duration::from_secs(30) => {
                let _ = e;
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(e) => return Err(e.into()),
        }
    };
    let mut req = format!("ws://{addr}/").into_client_request()?;
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        HeaderValue::from_static("foxglove.websocket.v1"),
    );
    let (mut ws, _) = tokio_tungstenite::client_async(req, tcp).await?;
    let t0 = Instant::now();
    let (mut messages, mut bytes) = (0u64, 0u64);
    while t0.elapsed().as_secs_f64() < secs {
        let Ok(m) = tokio::time::timeout(Duration::from_secs(1), ws.next()).await else {
            continue;
        };
        match m {
            Some(Ok(Message::Text(t))) => {
                let v: Value = serde_json::from_str(t.as_str())?;
                if v["op"] == "advertise" {
                    let subs: Vec<Value> = v["channels"]
                        .as_array()
                        .map(|a| {
                            a.iter()
                                .map(|c| json!({"id": c["id"], "channelId": c["id"]}))
                                .collect()
                        })
                        .unwrap_or_default();
                    ws.send(Message::text(
                        json!({"op": "subscribe", "subscriptions": subs}).to_string(),
                    ))
                    .await?;
                }
            }
            Some(Ok(Message::Binary(b))) => {
                messages += 1;
                bytes += b.len() as u64;
            }
            Some(Ok(_)) => {}
            Some(Err(e)) => return Err(e.into()),
            None => break,
        }
    }
    let s = t0.elapsed().as_secs_f64();
    println!(
        "{messages} messages, {bytes} bytes in {s:.1} s ({:.0} messages/s)",
        messages as f64 / s
    );
    Ok(())
}
