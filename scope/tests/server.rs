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
    let server = Server::start(
        ServerSettings::new(any_port, "<p>page</p>".into()),
        ring.clone(),
    )
    .unwrap();
    (server, ring)
}

fn sample(k: u64) -> Sample {
    Sample {
        time: k as f64 * 0.1,
        values: [
            k as f64,
            1.0 / (k as f64 + 1.0),
            -2.5,
            0.0,
            1e-9,
            7.0,
            8.0,
            k as f64 / 3.0,
        ],
    }
}

fn request(address: SocketAddr, head: &str) -> TcpStream {
    let mut socket = TcpStream::connect(address).unwrap();
    socket.write_all(head.as_bytes()).unwrap();
    socket
        .set_read_timeout(Some(Duration::from_secs(5)))
        .unwrap();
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
        assert!(
            Instant::now() < deadline,
            "sample {until} did not arrive: {text}"
        );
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
    let inner = data
        .strip_prefix("[[")
        .and_then(|d| d.strip_suffix("]]"))
        .expect("an array of rows");
    inner
        .split("],[")
        .map(|row| row.split(',').map(|x| x.parse().unwrap()).collect())
        .collect()
}

fn expected(seq: u64) -> Vec<f64> {
    let s = sample(seq);
    [vec![seq as f64, s.time], s.values.to_vec()].concat()
}

#[test]
fn the_page_is_served_and_the_stream_carries_backlog_then_frames() {
    let (server, ring) = start(100);
    let mut page = request(
        server.address(),
        &format!("GET / HTTP/1.1\r\nHost: {}\r\n\r\n", server.address()),
    );
    let mut text = String::new();
    page.read_to_string(&mut text).unwrap();
    assert!(
        text.starts_with("HTTP/1.1 200 OK\r\n") && text.ends_with("\r\n\r\n<p>page</p>"),
        "{text}"
    );
    // 150 samples pushed into a ring of 100: a client that joins gets the newest 100 (50 to
    // 149), exactly, then each further sample as it comes (one per frame at this pace).
    (0..150).for_each(|k| lock(&ring).push(sample(k)));
    let mut stream = request(
        server.address(),
        &format!("GET /events HTTP/1.1\r\nHost: {}\r\n\r\n", server.address()),
    );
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
    request(
        server.address(),
        &format!("DELETE / HTTP/1.1\r\nHost: {}\r\n\r\n", server.address()),
    )
    .read_to_string(&mut text)
    .unwrap();
    assert!(
        text.starts_with("HTTP/1.1 405 Method Not Allowed") && text.contains("read-only"),
        "{text}"
    );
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
    let mut stream = request(
        address,
        &format!("GET /events HTTP/1.1\r\nHost: {address}\r\n\r\n"),
    );
    let mut first = [0u8; 16];
    stream.read_exact(&mut first).unwrap();
    let taken = Server::start(
        ServerSettings::new(address, "".into()),
        Arc::new(Mutex::new(Ring::with_capacity(1))),
    )
    .unwrap_err();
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

/// The status line of the answer to `head`.
fn status_of(address: SocketAddr, head: &str) -> String {
    let mut text = String::new();
    let _ = request(address, head).read_to_string(&mut text);
    text.lines().next().unwrap_or_default().to_owned()
}

#[test]
fn only_the_loopback_names_of_the_server_are_answered() {
    // A page elsewhere that rebinds its own name to 127.0.0.1 sends its own name as Host.
    let (server, _) = start(10);
    let address = server.address();
    let port = address.port();
    for host in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("LOCALHOST:{port}"),
    ] {
        assert_eq!(
            status_of(address, &format!("GET / HTTP/1.1\r\nHost: {host}\r\n\r\n")),
            "HTTP/1.1 200 OK",
            "{host}"
        );
    }
    for head in [
        format!("GET / HTTP/1.1\r\nHost: attacker.example:{port}\r\n\r\n"),
        "GET /events HTTP/1.1\r\nHost: attacker.example\r\n\r\n".to_owned(),
        format!(
            "GET / HTTP/1.1\r\nHost: 127.0.0.1:{}\r\n\r\n",
            port.wrapping_add(1)
        ),
        "GET / HTTP/1.1\r\n\r\n".to_owned(),
    ] {
        assert_eq!(
            status_of(address, &head),
            "HTTP/1.1 421 Misdirected Request",
            "{head}"
        );
    }
}

#[test]
fn the_request_head_is_bounded_to_8_kib_and_to_the_timeout_as_a_whole() {
    let (server, _) = start(10);
    let address = server.address();
    // Exactly 8192 bytes with its blank line is a head; one byte more is not.
    let head = |length: usize| {
        let start = format!("GET / HTTP/1.1\r\nHost: {address}\r\nX: ");
        format!("{start}{}\r\n\r\n", "a".repeat(length - start.len() - 4))
    };
    assert_eq!(status_of(address, &head(8192)), "HTTP/1.1 200 OK");
    assert!(status_of(address, &head(8193)).starts_with("HTTP/1.1 431"));
    // A byte every 0.5 s keeps each read within its timeout; the head as a whole is not:
    // 408 after the 2 s I/O timeout, not hours later.
    let mut slow = TcpStream::connect(address).unwrap();
    slow.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let started = Instant::now();
    let mut answer = String::new();
    for byte in b"GET / HTTP/1.1\r\nX-Slow: aaaaaaaaaaaaa" {
        if slow.write_all(&[*byte]).is_err() || started.elapsed() > Duration::from_secs(4) {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    let _ = slow.read_to_string(&mut answer);
    assert!(
        answer.starts_with("HTTP/1.1 408 Request Timeout"),
        "{answer}"
    );
    assert!(
        started.elapsed() < Duration::from_secs(4),
        "{:?}",
        started.elapsed()
    );
}

#[test]
fn trickling_clients_holding_every_slot_do_not_lock_out_a_page_request() {
    // Twenty connections send a byte each 100 ms (each would take a slot for ever), for 3 s,
    // reconnecting when dropped; a GET / every 250 ms must be answered, each within 2 s.
    let (server, _) = start(10);
    let address = server.address();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let trickles: Vec<_> = (0..20)
        .map(|_| {
            let stop = stop.clone();
            std::thread::spawn(move || {
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    let Ok(mut socket) = TcpStream::connect(address) else {
                        continue;
                    };
                    while !stop.load(std::sync::atomic::Ordering::Relaxed)
                        && socket.write_all(b"G").is_ok()
                    {
                        std::thread::sleep(Duration::from_millis(100));
                    }
                }
            })
        })
        .collect();
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    let mut answered = 0;
    while started.elapsed() < Duration::from_secs(3) {
        let asked = Instant::now();
        let status = status_of(
            address,
            &format!("GET / HTTP/1.1\r\nHost: {address}\r\n\r\n"),
        );
        assert_eq!(status, "HTTP/1.1 200 OK", "after {:?}", started.elapsed());
        assert!(asked.elapsed() < Duration::from_secs(2));
        answered += 1;
        std::thread::sleep(Duration::from_millis(250));
    }
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    trickles.into_iter().for_each(|t| t.join().unwrap());
    assert!(answered >= 8, "{answered}");
}

#[test]
fn a_client_that_never_reads_the_stream_is_dropped_within_the_timeout() {
    // Frames flow (a sample every millisecond); the client's receive buffer is 4 KiB and it
    // never reads. The server must let it go about 2 s after it stopped taking bytes: then
    // what is buffered ends in end of file, not in more frames.
    let (server, ring) = start(100_000);
    let address = server.address();
    let pushing = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let pusher = std::thread::spawn({
        let (ring, pushing) = (ring.clone(), pushing.clone());
        move || {
            let mut k = 0;
            while pushing.load(std::sync::atomic::Ordering::Relaxed) {
                lock(&ring).push(sample(k));
                k += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    });
    let socket = socket_with_receive_buffer(4096);
    let mut socket = socket;
    socket
        .connect_timeout(&address, Duration::from_secs(1))
        .unwrap();
    socket
        .write_all(format!("GET /events HTTP/1.1\r\nHost: {address}\r\n\r\n").as_bytes())
        .unwrap();
    std::thread::sleep(Duration::from_secs(5));
    // Now drain: a dropped client reaches end of file (or a reset) quickly.
    socket
        .set_read_timeout(Some(Duration::from_secs(2)))
        .unwrap();
    let mut buffer = [0u8; 65536];
    let ended = loop {
        match socket.read(&mut buffer) {
            Ok(0) | Err(_) => break true,
            Ok(_) => {}
        }
    };
    pushing.store(false, std::sync::atomic::Ordering::Relaxed);
    pusher.join().unwrap();
    assert!(ended);
    // The server serves on.
    assert_eq!(
        status_of(
            address,
            &format!("GET / HTTP/1.1\r\nHost: {address}\r\n\r\n")
        ),
        "HTTP/1.1 200 OK"
    );
}

/// A TCP socket not yet connected with its receive buffer set (before the connection, so
/// that the window it announces is small).
fn socket_with_receive_buffer(bytes: libc::c_int) -> Unconnected {
    Unconnected {
        bytes,
        stream: None,
    }
}

/// A client socket made with a small receive buffer, then connected.
struct Unconnected {
    bytes: libc::c_int,
    stream: Option<TcpStream>,
}

impl Unconnected {
    fn connect_timeout(&mut self, address: &SocketAddr, _timeout: Duration) -> std::io::Result<()> {
        use std::os::fd::FromRawFd;
        let SocketAddr::V4(v4) = address else {
            panic!("an IPv4 test address")
        };
        // SAFETY: a new socket, its option set and connected by the C calls, then owned by TcpStream.
        unsafe {
            let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM, 0);
            assert!(fd >= 0);
            libc::setsockopt(
                fd,
                libc::SOL_SOCKET,
                libc::SO_RCVBUF,
                (&self.bytes as *const libc::c_int).cast(),
                4,
            );
            let mut sin: libc::sockaddr_in = std::mem::zeroed();
            sin.sin_family = libc::AF_INET as libc::sa_family_t;
            sin.sin_port = v4.port().to_be();
            sin.sin_addr.s_addr = u32::from(*v4.ip()).to_be();
            if libc::connect(
                fd,
                (&sin as *const libc::sockaddr_in).cast(),
                size_of::<libc::sockaddr_in>() as libc::socklen_t,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            self.stream = Some(TcpStream::from_raw_fd(fd));
        }
        Ok(())
    }
}

impl Read for Unconnected {
    fn read(&mut self, buffer: &mut [u8]) -> std::io::Result<usize> {
        self.stream.as_mut().expect("connected").read(buffer)
    }
}

impl Write for Unconnected {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        self.stream.as_mut().expect("connected").write(bytes)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl Unconnected {
    fn set_read_timeout(&self, timeout: Option<Duration>) -> std::io::Result<()> {
        self.stream
            .as_ref()
            .expect("connected")
            .set_read_timeout(timeout)
    }
}
