//! One process per card: a lock file per device (`flock`, so a crashed holder releases
//! it) holding the pid of its owner, named in the refusal of a second process.

use std::fs::{File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};

#[derive(Debug)]
pub struct DeviceLock {
    file: File,
    path: PathBuf,
}

impl DeviceLock {
    /// Takes the lock `<dir>/hw_bridge-<name>.lock`, or says who holds it.
    pub fn acquire(dir: &Path, name: &str) -> Result<DeviceLock, String> {
        let path = dir.join(format!("hw_bridge-{name}.lock"));
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| format!("cannot open the lock file {}: {e}", path.display()))?;
        // SAFETY: flock on a descriptor we own.
        if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
            let mut holder = String::new();
            let _ = file.read_to_string(&mut holder);
            let holder = holder.trim();
            let who = if holder.is_empty() { "another process".to_owned() } else { format!("process {holder}") };
            return Err(format!("the card is in use: {} is held by {who}", path.display()));
        }
        let pid = std::process::id();
        let written = file.set_len(0).and_then(|()| file.rewind()).and_then(|()| writeln!(file, "{pid}"));
        written.map_err(|e| format!("cannot write the lock file {}: {e}", path.display()))?;
        Ok(DeviceLock { file, path })
    }
}

impl Drop for DeviceLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
        // SAFETY: as above; closing the file would release it too.
        unsafe {
            libc::flock(self.file.as_raw_fd(), libc::LOCK_UN);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_holder_is_refused_with_the_pid_of_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let first = DeviceLock::acquire(dir.path(), "port-_dev_port-0x300").unwrap();
        // flock locks belong to the open file, so a second open in the same process conflicts too.
        let refusal = DeviceLock::acquire(dir.path(), "port-_dev_port-0x300").unwrap_err();
        assert!(refusal.contains(&format!("held by process {}", std::process::id())), "{refusal}");
        drop(first);
        assert!(DeviceLock::acquire(dir.path(), "port-_dev_port-0x300").is_ok());
    }
}
