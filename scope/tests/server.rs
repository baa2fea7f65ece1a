//! The server on its own, free of FMI: a raw socket reads what it serves. The event stream
//! is checked as JSON by `serde_json`, its numbers read by `str::parse`, and compared with
//! what was pushed into the ring; stopping frees the port at once; a taken port is named.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use scope::http::{Server, ServerError, ServerSettings, SharedRing};
use scope::ring::{lock, Ring};
use scope::Sample;

fn start(capacity: usize) -> (Server, SharedRing) {
    let ring: SharedRing = Arc::new(Mutex::new(Ring::with_capacity(capacity)));
    let any_port: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let server = Server::start(ServerSettings::new(any_port, "<p>page</p>".into()), ring.clone()).unwrap();
    (server, ring)
}

fn sample(k: u64) -> Sample {
    Sample { time: k as f64 * 0.1, values: [k as f64, 1.0 / (k as f64 + 1.0), -2.5, 0.0, 1e-9, 7.0, 8.0, k as f64 / 3.0] }
}

fn request(address: SocketAddr, head: &str) -> TcpStream {
    let mut socket = TcpStream::connect(address).unwrap();
    socket.write_all(head.as_bytes()).unwrap();
    socket.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    socket
}

/// The rows of the data lines read from now until `until` (a sequence number) arrives.
fn rows_until(socket: &mut TcpStream, until: f64) -> Vec<Vec<f64>> {
    let (mut text, mut buffer) = (String::new(), [0u8; 65536]);
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let rows: Vec<Vec<f64>> = text
            .split("\n\n")
            .filter_map(|event| event.lines().find_map(|line| line.strip_prefix("data: [")))
            .flat_map(|data| parse_rows(&format!("[{data}")))
            .collect();
        if rows.last().is_some_and(|row| row[0] == until) && text.ends_with("\n\n") {
            return rows;
        }
        assert!(Instant::now() < deadline, "sample {until} did not arrive: {text}");
        let n = socket.read(&mut buffer).unwrap();
        assert!(n > 0, "the stream ended early: {text}");
        text.push_str(std::str::from_utf8(&buffer[..n]).unwrap());
    }
}

/// A data line's rows: JSON (serde_json says), each number read by `str::parse`, which is
/// correctly rounded (serde_json's own float parsing, without its `float_roundtrip`
/// feature, can be an ulp off).
fn parse_rows(data: &str) -> Vec<Vec<f64>> {
    serde_json::from_str::<serde_json::Value>(data).expect("the data line is JSON");
    let inner = data.strip_prefix("[[").and_then(|d| d.strip_suffix("]]")).expect("an array of rows");
    inner.split("],[").map(|row| row.split(',').map(|x| x.parse().unwrap()).collect()).collect()
}

fn expected(seq: u64) -> Vec<f64> {
    let s = sample(seq);
    [vec![seq as f64, s.time], s.values.to_vec()].concat()
}

#[test]
fn the_page_is_served_and_the_stream_carries_backlog_then_frames() {
    let (server, ring) = start(100);
    let mut page = request(server.address(), "GET / HTTP/1.1\r\nHost: x\r\n\r\n");
    let mut text = String::new();
    page.read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 200 OK\r\n") && text.ends_with("\r\n\r\n<p>page</p>"), "{text}");
    // 150 samples pushed into a ring of 100: a client that joins gets the newest 100 (50 to
    // 149), exactly, then each further sample as it comes (one per frame at this pace).
    (0..150).for_each(|k| lock(&ring).push(sample(k)));
    let mut stream = request(server.address(), "GET /events HTTP/1.1\r\nHost: x\r\n\r\n");
    let backlog = rows_until(&mut stream, 149.0);
    assert_eq!(backlog, (50..150).map(expected).collect::<Vec<_>>());
    let mut live = Vec::new();
    for k in 150..155 {
        lock(&ring).push(sample(k));
        live.extend(rows_until(&mut stream, k as f64));
        std::thread::sleep(Duration::from_millis(60));
    }
    assert_eq!(live, (150..155).map(expected).collect::<Vec<_>>());
}

#[test]
fn refuses_what_is_not_a_get_and_bounds_the_request_head() {
    let (server, _) = start(10);
    let mut text = String::new();
    request(server.address(), "DELETE / HTTP/1.1\r\nHost: x\r\n\r\n").read_to_string(&mut text).unwrap();
    assert!(text.starts_with("HTTP/1.1 405 Method Not Allowed") && text.contains("read-only"), "{text}");
    text.clear();
    let huge = format!("GET / HTTP/1.1\r\nX: {}\r\n\r\n", "a".repeat(20_000));
    let mut socket = TcpStream::connect(server.address()).unwrap();
    let _ = socket.write_all(huge.as_bytes()); // the server may close before it has read it all
    let _ = socket.read_to_string(&mut text);
    assert!(text.starts_with("HTTP/1.1 431"), "{text}");
}

#[test]
fn stopping_frees_the_port_at_once_and_a_taken_port_is_named() {
    let (mut server, _) = start(10);
    let address = server.address();
    let mut stream = request(address, "GET /events HTTP/1.1\r\nHost: x\r\n\r\n");
    let mut first = [0u8; 16];
    stream.read_exact(&mut first).unwrap();
    let taken = Server::start(ServerSettings::new(address, "".into()), Arc::new(Mutex::new(Ring::with_capacity(1)))).unwrap_err();
    assert!(matches!(taken, ServerError::PortInUse { .. }));
    assert_eq!(
        taken.to_string(),
        format!("port {} on 127.0.0.1 is in use (another program, or another Scope, listens there): choose another port, or 0 to switch the scope off", address.port())
    );
    server.stop();
    // The client is let go, and the port can be listened on again (std sets SO_REUSEADDR).
    let mut rest = Vec::new();
    stream.read_to_end(&mut rest).unwrap();
    TcpListener::bind(address).expect("the port is free");
}
