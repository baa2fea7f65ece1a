//! The guardian's Windows parts. The FMU's half starts `hw-bridge-guardian.exe` (shipped
//! beside the FMU's DLL) with its channel on standard input and output (anonymous pipes),
//! without a console window of its own (`CREATE_NO_WINDOW`: closing the master's console
//! does not take it down with the master) and in a process group of its own. Two threads
//! of the FMU's carry the channel, so that a heartbeat never blocks the master; both are
//! joined before the guardian is let go. The guardian's half waits on its channel's end
//! of file and on the master's process handle (`WaitForSingleObject`), each in a thread
//! of its own, and on the heartbeat's deadline. The card's claim, a named mutex, it opens
//! beside the master's ([`crate::backends::Claim::Master`]).

use std::io::{Read, Write};
use std::os::windows::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TryRecvError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use windows_sys::Win32::Foundation::{GetLastError, HMODULE};
use windows_sys::Win32::System::LibraryLoader::{
    GetModuleFileNameW, GetModuleHandleExW, GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS,
    GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
};
use windows_sys::Win32::System::Threading::{
    OpenProcess, WaitForSingleObject, CREATE_NEW_PROCESS_GROUP, CREATE_NO_WINDOW, INFINITE,
    PROCESS_SYNCHRONIZE,
};

use super::watch::Event;
use super::EXECUTABLE;

/// How many messages to the guardian may wait for its pipe; beyond, a heartbeat is dropped
/// (a guardian that reads none acts on its deadline all the same).
const QUEUE: usize = 64;

/// `hw-bridge-guardian.exe` beside the DLL (or program) this code is linked into.
pub fn beside_this_library() -> Result<PathBuf, String> {
    let mut module: HMODULE = std::ptr::null_mut();
    // SAFETY: the address of a function of this module; its handle's count is not changed.
    let found = unsafe {
        GetModuleHandleExW(
            GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS | GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT,
            beside_this_library as *const u16,
            &mut module,
        )
    };
    if found == 0 {
        // SAFETY: no preconditions.
        let error = unsafe { GetLastError() };
        return Err(format!(
            "cannot find the file of the FMU's DLL (Windows error {error})"
        ));
    }
    let mut name = vec![0u16; 32 * 1024];
    // SAFETY: a buffer of the length given.
    let length = unsafe { GetModuleFileNameW(module, name.as_mut_ptr(), name.len() as u32) };
    if length == 0 || length as usize >= name.len() {
        return Err("cannot read the path of the FMU's DLL (GetModuleFileNameW)".to_owned());
    }
    let library = PathBuf::from(String::from_utf16_lossy(&name[..length as usize]));
    Ok(library.with_file_name(format!("{EXECUTABLE}.exe")))
}

/// The FMU's end of the channel to its running guardian.
#[derive(Debug)]
pub struct Link {
    child: Child,
    /// To the thread that writes the guardian's standard input; dropped to close it.
    outgoing: Option<SyncSender<Vec<u8>>>,
    /// From the thread that reads its standard output; disconnected at its end of file.
    incoming: Receiver<Vec<u8>>,
    threads: Vec<JoinHandle<()>>,
}

fn write_all(mut stdin: ChildStdin, messages: Receiver<Vec<u8>>) {
    for message in messages {
        if stdin.write_all(&message).is_err() {
            return;
        }
    }
}

fn read_all(mut stdout: ChildStdout, into: mpsc::Sender<Vec<u8>>) {
    let mut buffer = [0u8; 512];
    while let Ok(n @ 1..) = stdout.read(&mut buffer) {
        if into.send(buffer[..n].to_vec()).is_err() {
            return;
        }
    }
}

impl Link {
    /// Starts `executable` with its channel on its standard input and output.
    pub fn spawn(executable: &Path) -> Result<Link, String> {
        if !executable.is_file() {
            return Err(format!("the guardian {} cannot be found; it ships beside the FMU's DLL, and a real card is not driven without it", executable.display()));
        }
        let mut child = Command::new(executable)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .creation_flags(CREATE_NO_WINDOW | CREATE_NEW_PROCESS_GROUP)
            .spawn()
            .map_err(|e| format!("cannot start the guardian {}: {e}", executable.display()))?;
        let (stdin, stdout) = (
            child.stdin.take().expect("stdin is piped"),
            child.stdout.take().expect("stdout is piped"),
        );
        let (outgoing, messages) = mpsc::sync_channel(QUEUE);
        let (lines, incoming) = mpsc::channel();
        let threads = vec![
            std::thread::spawn(move || write_all(stdin, messages)),
            std::thread::spawn(move || read_all(stdout, lines)),
        ];
        Ok(Link {
            child,
            outgoing: Some(outgoing),
            incoming,
            threads,
        })
    }

    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Queues `bytes` for the guardian without waiting; false if it is gone or not reading.
    pub fn send(&self, bytes: &[u8]) -> bool {
        self.outgoing
            .as_ref()
            .is_some_and(|outgoing| outgoing.try_send(bytes.to_vec()).is_ok())
    }

    /// Appends what the guardian has said to `pending`, waiting up to `wait` for it to say
    /// something; true once its end has closed.
    pub fn receive(&mut self, pending: &mut Vec<u8>, wait: Duration) -> Result<bool, String> {
        if !wait.is_zero() {
            match self.incoming.recv_timeout(wait) {
                Ok(bytes) => pending.extend_from_slice(&bytes),
                Err(RecvTimeoutError::Timeout) => return Ok(false),
                Err(RecvTimeoutError::Disconnected) => return Ok(true),
            }
        }
        loop {
            match self.incoming.try_recv() {
                Ok(bytes) => pending.extend_from_slice(&bytes),
                Err(TryRecvError::Empty) => return Ok(false),
                Err(TryRecvError::Disconnected) => return Ok(true),
            }
        }
    }

    /// Closes the FMU's sending side once what is queued is written: the guardian sees the
    /// end of its standard input.
    pub fn close(&mut self) {
        self.outgoing = None;
    }

    /// Waits up to `within` for the guardian to exit, then kills it; then joins the
    /// channel's threads, so that none runs on once the DLL may be unloaded.
    pub fn reap(&mut self, within: Duration) {
        let until = Instant::now() + within;
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) | Err(_) => break,
                Ok(None) if Instant::now() >= until => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    break;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        self.outgoing = None;
        for thread in self.threads.drain(..) {
            let _ = thread.join();
        }
    }
}

/// The guardian's side: its channel (standard input and output) and, once it watches the
/// master, the events of the threads that wait on the channel and on the master's process.
pub struct Watched {
    events: Option<Receiver<Event>>,
}

impl Watched {
    pub fn open() -> Result<Watched, String> {
        Ok(Watched { events: None })
    }

    /// The orders: the first line on standard input (never an argument, which any local
    /// user could read in the process list).
    pub fn orders(&mut self) -> std::io::Result<Option<Vec<u8>>> {
        super::read_line(&mut std::io::stdin().lock())
    }

    /// A line to the FMU; a master gone is no reason to stop.
    pub fn say(&mut self, line: &str) {
        let mut out = std::io::stdout().lock();
        let _ = out.write_all(format!("{line}\n").as_bytes());
        let _ = out.flush();
    }

    /// Starts watching for the end of `master`: its process handle, and the end of the
    /// channel, each waited on by a thread of its own.
    pub fn watch_master(&mut self, master: u32) -> Result<(), String> {
        // SAFETY: the handle is checked, and only waited on.
        let process = unsafe { OpenProcess(PROCESS_SYNCHRONIZE, 0, master) };
        if process.is_null() {
            // SAFETY: no preconditions.
            let error = unsafe { GetLastError() };
            return Err(format!(
                "cannot watch the master, process {master} (Windows error {error})"
            ));
        }
        let (events, received) = mpsc::channel();
        let on_process = events.clone();
        let process = process as usize;
        std::thread::spawn(move || {
            // SAFETY: the process handle opened above, never closed while the guardian lives.
            unsafe { WaitForSingleObject(process as _, INFINITE) };
            let reason =
                format!("the master (process {master}) ended (its process handle was signalled)");
            let _ = on_process.send(Event::MasterGone(reason));
        });
        std::thread::spawn(move || {
            let mut buffer = [0u8; 256];
            loop {
                match std::io::stdin().lock().read(&mut buffer) {
                    Ok(n @ 1..) => {
                        let _ = events.send(Event::Received(buffer[..n].to_vec()));
                    }
                    _ => {
                        let reason = format!("the master (process {master}) ended: its end of the guardian's channel closed");
                        let _ = events.send(Event::MasterGone(reason));
                        return;
                    }
                }
            }
        });
        self.events = Some(received);
        Ok(())
    }

    /// Nothing to ask: the thread on the master's process handle reports its end even if
    /// it came before.
    pub fn master_gone(&self) -> Option<String> {
        None
    }

    /// The next thing that happens, waiting up to `wait` (for ever if `None`).
    pub fn next(&mut self, wait: Option<Duration>) -> Event {
        let Some(events) = &self.events else {
            return Event::Failed("the guardian does not watch a master".to_owned());
        };
        let event = match wait {
            Some(wait) => events
                .recv_timeout(wait)
                .map_err(|e| e == RecvTimeoutError::Timeout),
            None => events.recv().map_err(|_| false),
        };
        match event {
            Ok(event) => event,
            Err(true) => Event::Quiet,
            Err(false) => Event::Failed("the guardian's watching threads ended".to_owned()),
        }
    }
}
