//! The `socket` backend: the card's port I/O carried to `hw-rig-emulator` (or anything that
//! speaks [`crate::wire`]) in another process, on a Unix socket (`unix:PATH`) or loopback
//! TCP (`tcp:127.0.0.1:PORT`). The driver, the codec and every safety path run unchanged;
//! only the bytes travel. The process at the other end holds the card's lock: it grants the
//! card to one session at a time, which the FMU's guardian joins.

use std::io::{self, BufReader, Read};
use std::net::{TcpStream, ToSocketAddrs};
use std::os::fd::AsRawFd;
use std::os::unix::net::UnixStream;
use std::time::Duration;

use super::BackendError;
use crate::ports::{PortError, PortIo};
use crate::wire::{self, Request};

/// How long one access waits for its answer: a card answers in microseconds, so an
/// emulator that is silent this long is gone or stuck.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(1);

#[derive(Debug)]
enum Stream {
    Unix(UnixStream),
    Tcp(TcpStream),
}

impl Read for Stream {
    fn read(&mut self, bytes: &mut [u8]) -> io::Result<usize> {
        match self {
            Stream::Unix(s) => s.read(bytes),
            Stream::Tcp(s) => s.read(bytes),
        }
    }
}

/// Where the card is served: `unix:PATH` or `tcp:HOST:PORT` with a loopback host.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    Unix(String),
    Tcp(std::net::SocketAddr),
}

impl Address {
    pub fn parse(text: &str) -> Result<Address, String> {
        if let Some(path) = text.strip_prefix("unix:") {
            if path.is_empty() {
                return Err("unix: names no socket path".to_owned());
            }
            return Ok(Address::Unix(path.to_owned()));
        }
        let Some(host_port) = text.strip_prefix("tcp:") else {
            return Err(format!("{text:?} is neither unix:PATH nor tcp:HOST:PORT"));
        };
        let address = host_port
            .to_socket_addrs()
            .map_err(|e| format!("{host_port:?} is no HOST:PORT: {e}"))?
            .next()
            .ok_or(format!("{host_port:?} names no address"))?;
        if !address.ip().is_loopback() {
            return Err(format!(
                "{} is not a loopback address: the card is served to this machine only",
                address.ip()
            ));
        }
        Ok(Address::Tcp(address))
    }
}

#[derive(Debug)]
pub struct SocketPort {
    reader: BufReader<Stream>,
    device: String,
    session: u64,
    /// Why the connection is out of step, once an access failed (a late answer would be
    /// taken for the next one's): every later access fails with it.
    broken: Option<String>,
}

impl SocketPort {
    /// Connects to `device` and joins `session` (0: asks for the card, which the server
    /// refuses, naming its holders, while another session has it).
    pub fn open(device: &str, session: u64) -> Result<SocketPort, BackendError> {
        let fail = |reason: String| BackendError::Open {
            backend: "socket",
            device: device.to_owned(),
            reason,
        };
        let stream = match Address::parse(device).map_err(fail)? {
            Address::Unix(path) => {
                let stream = UnixStream::connect(&path).map_err(|e| fail(e.to_string()))?;
                stream
                    .set_read_timeout(Some(ANSWER_TIMEOUT))
                    .and(stream.set_write_timeout(Some(ANSWER_TIMEOUT)))
                    .map_err(|e| fail(e.to_string()))?;
                Stream::Unix(stream)
            }
            Address::Tcp(address) => {
                let stream = TcpStream::connect_timeout(&address, ANSWER_TIMEOUT)
                    .map_err(|e| fail(e.to_string()))?;
                stream.set_nodelay(true).map_err(|e| fail(e.to_string()))?;
                stream
                    .set_read_timeout(Some(ANSWER_TIMEOUT))
                    .and(stream.set_write_timeout(Some(ANSWER_TIMEOUT)))
                    .map_err(|e| fail(e.to_string()))?;
                Stream::Tcp(stream)
            }
        };
        let mut port = SocketPort {
            reader: BufReader::new(stream),
            device: device.to_owned(),
            session,
            broken: None,
        };
        port.send(&Request::Hello {
            session,
            pid: std::process::id(),
        })
        .map_err(|e| fail(e.to_string()))?;
        match wire::answer::<8>(&mut port.reader).map_err(|e| fail(e.to_string()))? {
            Ok(granted) => port.session = u64::from_le_bytes(granted),
            Err(refusal) => return Err(fail(refusal)),
        }
        Ok(port)
    }

    /// The session the server granted, for the guardian to join.
    pub fn session(&self) -> u64 {
        self.session
    }

    /// Sends a request whole, with MSG_NOSIGNAL: a server gone is an error of the access,
    /// never a SIGPIPE that kills the master.
    fn send(&mut self, request: &Request) -> io::Result<()> {
        let fd = match self.reader.get_ref() {
            Stream::Unix(s) => s.as_raw_fd(),
            Stream::Tcp(s) => s.as_raw_fd(),
        };
        let bytes = request.encode();
        let mut sent = 0;
        while sent < bytes.len() {
            // SAFETY: send from a live buffer on our open socket.
            let n = unsafe {
                libc::send(
                    fd,
                    bytes[sent..].as_ptr().cast(),
                    bytes.len() - sent,
                    libc::MSG_NOSIGNAL,
                )
            };
            match n {
                n if n > 0 => sent += n as usize,
                _ => {
                    let error = io::Error::last_os_error();
                    if error.kind() != io::ErrorKind::Interrupted {
                        return Err(error);
                    }
                }
            }
        }
        Ok(())
    }

    fn exchange<const N: usize>(
        &mut self,
        request: Request,
        direction: &'static str,
        offset: u16,
    ) -> Result<[u8; N], PortError> {
        let device = self.device.clone();
        let error = |reason: String| PortError {
            device,
            direction,
            offset,
            reason,
        };
        if let Some(reason) = &self.broken {
            return Err(error(format!(
                "the connection failed before ({reason}) and is not used again"
            )));
        }
        match self
            .send(&request)
            .and_then(|()| wire::answer::<N>(&mut self.reader))
        {
            Ok(answer) => answer.map_err(error),
            Err(e) => {
                self.broken = Some(e.to_string());
                Err(error(e.to_string()))
            }
        }
    }

    /// Writes a note into the server's trace.
    pub fn note(&mut self, text: &str) -> Result<(), PortError> {
        self.exchange::<0>(Request::Note(text.to_owned()), "note", 0)
            .map(|_| ())
    }
}

impl Drop for SocketPort {
    /// Ends the connection and waits (within the answer timeout) for the server to close its
    /// side, which it does once it has let the session go: a new session asked for right
    /// after (the FMU initialised again) is not refused by this one.
    fn drop(&mut self) {
        let stream = self.reader.get_ref();
        let _ = match stream {
            Stream::Unix(s) => s.shutdown(std::net::Shutdown::Write),
            Stream::Tcp(s) => s.shutdown(std::net::Shutdown::Write),
        };
        let mut rest = [0u8; 64];
        while self.reader.get_mut().read(&mut rest).is_ok_and(|n| n > 0) {}
    }
}

impl PortIo for SocketPort {
    fn read(&mut self, offset: u16) -> Result<u8, PortError> {
        Ok(self.exchange::<1>(Request::Read { offset }, "read", offset)?[0])
    }

    fn write(&mut self, offset: u16, value: u8) -> Result<(), PortError> {
        self.exchange::<0>(Request::Write { offset, value }, "write", offset)
            .map(|_| ())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn addresses_are_unix_paths_or_loopback_ports() {
        assert_eq!(
            Address::parse("unix:/run/card.sock"),
            Ok(Address::Unix("/run/card.sock".to_owned()))
        );
        assert_eq!(
            Address::parse("tcp:127.0.0.1:5000"),
            Ok(Address::Tcp("127.0.0.1:5000".parse().unwrap()))
        );
        assert_eq!(
            Address::parse("tcp:[::1]:5000"),
            Ok(Address::Tcp("[::1]:5000".parse().unwrap()))
        );
        assert_eq!(
            Address::parse("tcp:10.0.0.7:5000"),
            Err(
                "10.0.0.7 is not a loopback address: the card is served to this machine only"
                    .to_owned()
            )
        );
        assert_eq!(
            Address::parse("/dev/port"),
            Err("\"/dev/port\" is neither unix:PATH nor tcp:HOST:PORT".to_owned())
        );
        assert_eq!(
            Address::parse("unix:"),
            Err("unix: names no socket path".to_owned())
        );
        assert!(Address::parse("tcp:127.0.0.1")
            .unwrap_err()
            .starts_with("\"127.0.0.1\" is no HOST:PORT"));
    }
}
