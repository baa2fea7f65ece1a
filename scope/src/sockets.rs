//! What the server asks of the operating system about its sockets, one version for Unix
//! and one for Windows: waiting for a connection on the listener for a bounded time, and
//! how much a client has left unread (a client that never reads is dropped on it).

use std::net::{TcpListener, TcpStream};

/// How long the accept thread waits for a connection before it looks at its flags again.
pub const ACCEPT_POLL_MS: i32 = 20;

#[cfg(unix)]
mod platform {
    use super::*;
    use std::os::fd::AsRawFd;

    /// Waits up to [`ACCEPT_POLL_MS`] for a connection to accept (`poll`).
    pub fn wait_for_connection(listener: &TcpListener) {
        let mut waiting = libc::pollfd {
            fd: listener.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one pollfd of the listener, which outlives the call.
        unsafe { libc::poll(&mut waiting, 1, ACCEPT_POLL_MS) };
    }

    /// Nothing to set: the unsent bytes are read back on each write.
    pub fn prepare(_socket: &TcpStream) {}

    /// The bytes of the socket's send queue the client has not yet acknowledged (`SIOCOUTQ`).
    pub fn unsent_bytes(socket: &TcpStream) -> Option<u64> {
        let mut unsent: libc::c_int = 0;
        // SAFETY: SIOCOUTQ writes one int.
        let status = unsafe { libc::ioctl(socket.as_raw_fd(), libc::TIOCOUTQ, &mut unsent) };
        (status == 0).then_some(unsent.max(0) as u64)
    }
}

#[cfg(windows)]
mod platform {
    use super::*;
    use std::os::windows::io::AsRawSocket;
    use windows_sys::Win32::Networking::WinSock::{
        setsockopt, WSAPoll, POLLRDNORM, SOCKET, SOL_SOCKET, SO_SNDBUF, WSAPOLLFD,
    };

    /// The send buffer of a client's socket, so that a client that never reads fills it
    /// soon and the write's timeout drops it (Windows has no count of the unsent bytes).
    const SEND_BUFFER: i32 = 64 * 1024;

    /// Waits up to [`ACCEPT_POLL_MS`] for a connection to accept (`WSAPoll`).
    pub fn wait_for_connection(listener: &TcpListener) {
        let mut waiting = WSAPOLLFD {
            fd: listener.as_raw_socket() as SOCKET,
            events: POLLRDNORM,
            revents: 0,
        };
        // SAFETY: one WSAPOLLFD of the listener, which outlives the call.
        unsafe { WSAPoll(&mut waiting, 1, ACCEPT_POLL_MS) };
    }

    /// Caps the send buffer at [`SEND_BUFFER`].
    pub fn prepare(socket: &TcpStream) {
        let size = SEND_BUFFER;
        // SAFETY: an int option of the size given, on the stream's open socket.
        unsafe {
            setsockopt(
                socket.as_raw_socket() as SOCKET,
                SOL_SOCKET,
                SO_SNDBUF,
                (&size as *const i32).cast(),
                4,
            )
        };
    }

    /// Not known on Windows: the capped send buffer and the write's timeout stand in.
    pub fn unsent_bytes(_socket: &TcpStream) -> Option<u64> {
        None
    }
}

pub use platform::{prepare, unsent_bytes, wait_for_connection};
