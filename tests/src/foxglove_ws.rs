//! The Foxglove WebSocket protocol from the viewer's side, for the tests of the live bridge
//! (`balance-foxglove`, local or `--zenoh`): the port it announces, and a client connected
//! with the protocol's subprotocol, as the Foxglove app connects.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use crate::{Namespace, Reaped, PATIENCE};

/// A client's socket.
pub type Socket = tungstenite::WebSocket<TcpStream>;

/// The WebSocket port a `balance-foxglove` announces (`ws://127.0.0.1:PORT`) in the
/// namespace's file `log`; the panic has its log when it exits or never listens.
pub fn announced_port(ns: &Namespace, log: &str, bridge: &mut Reaped) -> u16 {
    let deadline = Instant::now() + PATIENCE;
    loop {
        let text = ns.read(log);
        if let Some(port) = text
            .split("ws://127.0.0.1:")
            .nth(1)
            .and_then(|rest| rest.split_whitespace().next())
            .and_then(|p| p.parse().ok())
        {
            return port;
        }
        if let Ok(Some(status)) = bridge.0.try_wait() {
            panic!("balance-foxglove exited {status}: {text}");
        }
        assert!(
            Instant::now() < deadline,
            "balance-foxglove never listened: {text}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A client of the server on 127.0.0.1:`port`, speaking `foxglove.sdk.v1`; reads time out
/// after [`PATIENCE`].
pub fn connect(port: u16) -> Socket {
    use tungstenite::client::IntoClientRequest;
    let stream = TcpStream::connect(("127.0.0.1", port)).expect("the server accepts");
    stream.set_read_timeout(Some(PATIENCE)).unwrap();
    let mut request = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    tungstenite::client(request, stream)
        .expect("WebSocket handshake")
        .0
}
