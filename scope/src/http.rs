//! The scope's HTTP server, on threads of its own and free of FFI. One frame thread owns
//! the listening socket: about 30 times a second it accepts new connections, takes the
//! decimated sample of the frame from the ring buffer and hands it to every event-stream
//! client's bounded queue without waiting. Each connection has a thread that reads its
//! request and writes the page or the stream, with socket timeouts; a client whose queue
//! is full (a slow or vanished browser) is dropped, never waited for. Only `GET` and `HEAD`
//! are answered: the page is read-only. Stopping sends a last frame (the last sample),
//! gives the clients a moment to write it, shuts every socket, joins every thread and
//! closes the port before [`Server::stop`] returns.

use std::io::{self, Read, Write};
use std::net::{IpAddr, Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use crate::decimate::{Decimator, FrameClock, FRAMES_PER_SECOND};
use crate::events;
use crate::ring::{lock, Ring};
use crate::Sample;

/// The ring buffer the master records into and the server reads.
pub type SharedRing = Arc<Mutex<Ring<Sample>>>;

/// Connections served at once; more are closed at once.
const MAX_CONNECTIONS: usize = 16;
/// The longest request head read.
const MAX_HEAD: usize = 8 * 1024;
/// Samples per message of a new client's backlog (one lock of the ring each).
const BACKLOG_CHUNK: usize = 1024;
/// On stop, how long clients may take to write what they were sent before their sockets
/// are shut (a stalled one delays the stop by this much at most).
const FINAL_WRITES: Duration = Duration::from_millis(100);
/// A stream without new samples gets a comment this often, so that a vanished browser is
/// noticed and its thread ends.
const KEEP_ALIVE: Duration = Duration::from_secs(1);

#[derive(Debug, Clone)]
pub struct ServerSettings {
    pub address: SocketAddr,
    /// The page served at `/`.
    pub page: Arc<str>,
    pub frame_period: Duration,
    /// Frames a client may have waiting before it is dropped as too slow.
    pub client_queue: usize,
    /// Read and write timeout of every connection.
    pub io_timeout: Duration,
}

impl ServerSettings {
    /// Frames at [`FRAMES_PER_SECOND`], two seconds of frames queued per client, 2 s timeouts.
    pub fn new(address: SocketAddr, page: Arc<str>) -> Self {
        ServerSettings {
            address,
            page,
            frame_period: Duration::from_secs(1) / FRAMES_PER_SECOND,
            client_queue: 2 * FRAMES_PER_SECOND as usize,
            io_timeout: Duration::from_secs(2),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error("port {port} on {ip} is in use (another program, or another Scope, listens there): choose another port, or 0 to switch the scope off")]
    PortInUse { ip: IpAddr, port: u16 },
    #[error("cannot listen on {address}: {source}")]
    Listen { address: SocketAddr, source: io::Error },
    #[error("cannot start the scope's server thread: {0}")]
    Thread(io::Error),
}

/// A running server; dropping it stops it.
#[derive(Debug)]
pub struct Server {
    address: SocketAddr,
    stop: Arc<AtomicBool>,
    frames: Option<JoinHandle<()>>,
}

/// What every thread of a server reads.
struct Shared {
    settings: ServerSettings,
    ring: SharedRing,
    /// Names this run of the server in the event stream.
    run: u64,
}

/// What a client's thread writes, in order.
enum Message {
    /// Every sample kept with a sequence number below `until`: those sent before it joined.
    Backlog { until: u64 },
    Frame(Arc<str>),
}

/// An event-stream client, as the frame thread sees it.
struct Client {
    queue: SyncSender<Message>,
    /// To shut the socket when dropping the client (a slow one); on stop its connection shuts it.
    socket: TcpStream,
}

/// A connection's thread, and its socket to shut on stop.
struct Connection {
    socket: TcpStream,
    thread: JoinHandle<()>,
}

impl Server {
    /// Listens on the settings' address (port 0: any free port) and starts the frame thread.
    pub fn start(settings: ServerSettings, ring: SharedRing) -> Result<Server, ServerError> {
        let requested = settings.address;
        let listen_error = |source: io::Error| match source.kind() {
            io::ErrorKind::AddrInUse => ServerError::PortInUse { ip: requested.ip(), port: requested.port() },
            _ => ServerError::Listen { address: requested, source },
        };
        let listener = TcpListener::bind(requested).map_err(listen_error)?;
        let address = listener.local_addr().map_err(listen_error)?;
        listener.set_nonblocking(true).map_err(listen_error)?;
        let run = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        let shared = Arc::new(Shared { settings, ring, run });
        let stop = Arc::new(AtomicBool::new(false));
        let frames = thread::Builder::new()
            .name("scope-frames".to_owned())
            .spawn({
                let stop = stop.clone();
                move || run_frames(&listener, &shared, &stop)
            })
            .map_err(ServerError::Thread)?;
        Ok(Server { address, stop, frames: Some(frames) })
    }

    /// The address it listens on.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// Stops every thread and closes the port; returns when it is closed.
    pub fn stop(&mut self) {
        if let Some(frames) = self.frames.take() {
            self.stop.store(true, Ordering::Release);
            frames.thread().unpark();
            let _ = frames.join();
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.stop();
    }
}

/// The frame thread: accepts, decimates, hands frames out; on stop, shuts and joins all.
fn run_frames(listener: &TcpListener, shared: &Arc<Shared>, stop: &AtomicBool) {
    let (register, registrations) = mpsc::channel::<Client>();
    let mut connections: Vec<Connection> = Vec::new();
    let mut clients: Vec<Client> = Vec::new();
    let mut decimator = Decimator::default();
    let mut clock = FrameClock::new(shared.settings.frame_period);
    let mut last_message = Instant::now();
    while !stop.load(Ordering::Acquire) {
        accept(listener, shared, &register, &mut connections);
        for client in registrations.try_iter() {
            if client.queue.try_send(Message::Backlog { until: decimator.sent() }).is_ok() {
                clients.push(client);
            }
        }
        let frame = decimator.frame(&lock(&shared.ring));
        let message: Option<Arc<str>> = match frame {
            Some(row) => Some(events::samples_event([row]).into()),
            None if last_message.elapsed() >= KEEP_ALIVE => Some(":\n\n".into()),
            None => None,
        };
        if let Some(text) = message {
            last_message = Instant::now();
            clients.retain(|client| deliver(client, &text));
        }
        thread::park_timeout(clock.until_next(Instant::now()));
    }
    // Registrations still pending are discarded, later ones fail: no thread waits for a frame.
    drop(registrations);
    // A last frame, so that a page ends on the last sample recorded; dropping the queues
    // lets each client's thread end once it has written what it holds, for a moment.
    if let Some(row) = decimator.frame(&lock(&shared.ring)) {
        let text: Arc<str> = events::samples_event([row]).into();
        clients.retain(|client| deliver(client, &text));
    }
    drop(clients);
    let grace = Instant::now() + FINAL_WRITES;
    while connections.iter().any(|c| !c.thread.is_finished()) && Instant::now() < grace {
        thread::sleep(Duration::from_millis(1));
    }
    // Every client's socket is a clone of its connection's: shutting the one shuts the other.
    for connection in connections {
        let _ = connection.socket.shutdown(Shutdown::Both);
        let _ = connection.thread.join();
    }
}

/// Queues a frame for a client without waiting; a client whose queue is full or whose
/// thread has ended is dropped (its socket shut, so that its thread ends too).
fn deliver(client: &Client, text: &Arc<str>) -> bool {
    let kept = client.queue.try_send(Message::Frame(text.clone())).is_ok();
    if !kept {
        let _ = client.socket.shutdown(Shutdown::Both);
    }
    kept
}

/// Accepts every pending connection and gives each a thread; forgets finished ones.
fn accept(listener: &TcpListener, shared: &Arc<Shared>, register: &mpsc::Sender<Client>, connections: &mut Vec<Connection>) {
    let (finished, running): (Vec<_>, Vec<_>) = connections.drain(..).partition(|c| c.thread.is_finished());
    *connections = running;
    finished.into_iter().for_each(|c| drop(c.thread.join()));
    while let Ok((socket, _)) = listener.accept() {
        if connections.len() >= MAX_CONNECTIONS {
            continue; // dropped: closed at once
        }
        let Ok(own) = socket.try_clone() else { continue };
        let (shared, register) = (shared.clone(), register.clone());
        let spawned = thread::Builder::new().name("scope-client".to_owned()).spawn(move || {
            let _ = serve(own, &shared, &register);
        });
        if let Ok(thread) = spawned {
            connections.push(Connection { socket, thread });
        }
    }
}

/// Reads one request and answers it.
fn serve(mut socket: TcpStream, shared: &Shared, register: &mpsc::Sender<Client>) -> io::Result<()> {
    socket.set_nonblocking(false)?;
    socket.set_read_timeout(Some(shared.settings.io_timeout))?;
    socket.set_write_timeout(Some(shared.settings.io_timeout))?;
    let _ = socket.set_nodelay(true);
    let Some(head) = read_head(&mut socket)? else {
        return respond(&mut socket, "431 Request Header Fields Too Large", "text/plain", b"request head too large\n", true);
    };
    let mut headers = [httparse::EMPTY_HEADER; 64];
    let mut request = httparse::Request::new(&mut headers);
    let Ok(httparse::Status::Complete(_)) = request.parse(&head) else {
        return respond(&mut socket, "400 Bad Request", "text/plain", b"malformed request\n", true);
    };
    let method = request.method.unwrap_or_default();
    let path = request.path.unwrap_or_default().split('?').next().unwrap_or_default();
    let with_body = method == "GET";
    match (method, path) {
        ("GET" | "HEAD", "/") => respond(&mut socket, "200 OK", "text/html; charset=utf-8", shared.settings.page.as_bytes(), with_body),
        ("GET", "/events") => stream_events(socket, shared, register),
        ("GET" | "HEAD", _) => respond(&mut socket, "404 Not Found", "text/plain", b"not found: the scope serves / and /events\n", with_body),
        _ => respond(&mut socket, "405 Method Not Allowed", "text/plain", b"the scope is read-only: it answers GET and HEAD only\n", true),
    }
}

/// The request head up to its blank line; `None` if it is longer than [`MAX_HEAD`].
fn read_head(socket: &mut TcpStream) -> io::Result<Option<Vec<u8>>> {
    let mut head = Vec::with_capacity(1024);
    let mut buffer = [0u8; 1024];
    while !head.windows(4).any(|w| w == b"\r\n\r\n") {
        if head.len() > MAX_HEAD {
            return Ok(None);
        }
        let n = socket.read(&mut buffer)?;
        if n == 0 {
            return Err(io::ErrorKind::UnexpectedEof.into());
        }
        head.extend_from_slice(&buffer[..n]);
    }
    Ok(Some(head))
}

/// The page allows nothing from elsewhere: its script and style are inline, it connects
/// only to this server, and no other site may frame it.
const SECURITY_HEADERS: &str = "Content-Security-Policy: default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; connect-src 'self'; img-src 'self' data: blob:; frame-ancestors 'none'\r\nX-Content-Type-Options: nosniff\r\n";

fn respond(socket: &mut TcpStream, status: &str, content_type: &str, body: &[u8], with_body: bool) -> io::Result<()> {
    let head = format!(
        "HTTP/1.1 {status}\r\nContent-Type: {content_type}\r\nContent-Length: {}\r\nCache-Control: no-store\r\nConnection: close\r\n{SECURITY_HEADERS}\r\n",
        body.len()
    );
    socket.write_all(head.as_bytes())?;
    if with_body {
        socket.write_all(body)?;
    }
    socket.flush()
}

/// An event stream: registers with the frame thread, then writes the backlog and the frames
/// its queue receives until the socket fails or the server stops.
fn stream_events(mut socket: TcpStream, shared: &Shared, register: &mpsc::Sender<Client>) -> io::Result<()> {
    socket.write_all(events::RESPONSE_HEAD.as_bytes())?;
    socket.write_all(events::run_event(shared.run).as_bytes())?;
    let (queue, messages): (_, Receiver<Message>) = mpsc::sync_channel(shared.settings.client_queue.max(1));
    if register.send(Client { queue, socket: socket.try_clone()? }).is_err() {
        return Ok(()); // the server is stopping
    }
    let mut rows = Vec::with_capacity(BACKLOG_CHUNK);
    for message in messages {
        match message {
            Message::Backlog { until } => {
                let mut next = 0;
                loop {
                    rows.clear();
                    let first = lock(&shared.ring).copy_range(next, until, BACKLOG_CHUNK, &mut rows);
                    if rows.is_empty() {
                        break;
                    }
                    socket.write_all(events::samples_event((first..).zip(rows.iter().copied())).as_bytes())?;
                    next = first + rows.len() as u64;
                }
            }
            Message::Frame(text) => socket.write_all(text.as_bytes())?,
        }
    }
    Ok(())
}
