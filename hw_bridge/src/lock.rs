//! One process per card: an exclusive `flock` on the descriptor the backend opened on the
//! card's own device node (`/dev/port`, `/dev/comediN`), which only those allowed to use the
//! card can open. The kernel releases it when that descriptor closes or its holder dies.
//! No lock file is created anywhere, so no shared folder is written and no symbolic link
//! there can redirect a write. A refusal names the holders' pids, found by the node's inode
//! in `/proc/locks`.
//!
//! The node must be a character device; an ordinary file (what the tests drive in place of
//! `/dev/port`) only when the caller allows it.

use std::fs::File;
use std::mem::ManuallyDrop;
use std::os::fd::{FromRawFd, RawFd};
use std::os::unix::fs::MetadataExt;

/// Checks what `fd` (opened on `device`) is and takes its exclusive lock, or says why not.
pub fn lock_device(fd: RawFd, device: &str, ordinary_file_allowed: bool) -> Result<(), String> {
    // SAFETY: `fd` is open and owned by the backend; ManuallyDrop leaves it open.
    let file = ManuallyDrop::new(unsafe { File::from_raw_fd(fd) });
    let metadata = file
        .metadata()
        .map_err(|e| format!("cannot inspect {device}: {e}"))?;
    let kind = metadata.file_type();
    if !(std::os::unix::fs::FileTypeExt::is_char_device(&kind)
        || (kind.is_file() && ordinary_file_allowed))
    {
        return Err(format!("{device} is {}, not the character device of a card (device_may_be_file allows an ordinary file, for tests)", files::kind_name(kind)));
    }
    // SAFETY: flock on the open descriptor.
    if unsafe { libc::flock(fd, libc::LOCK_EX | libc::LOCK_NB) } == 0 {
        return Ok(());
    }
    let error = std::io::Error::last_os_error();
    if error.raw_os_error() != Some(libc::EWOULDBLOCK) {
        return Err(format!("cannot lock {device}: {error}"));
    }
    let holders = std::fs::read_to_string("/proc/locks")
        .map(|table| holders(&table, metadata.dev(), metadata.ino()))
        .unwrap_or_default();
    let who = match holders.as_slice() {
        [] => "another process".to_owned(),
        [pid] => format!("process {pid}"),
        pids => format!(
            "processes {}",
            pids.iter()
                .map(u32::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    Err(format!("the card is in use: {device} is locked by {who}"))
}

/// The pids of the `flock` holders of the inode `inode` on the filesystem `dev`, from the
/// text of `/proc/locks` (`1: FLOCK  ADVISORY  WRITE 4242 00:05:1034 0 EOF`: the
/// filesystem as major:minor in hex, then the inode).
fn holders(table: &str, dev: u64, inode: u64) -> Vec<u32> {
    let inode = format!("{}:{inode}", files::proc_device(dev));
    let mut pids: Vec<u32> = table
        .lines()
        .filter(|line| !line.contains("->"))
        .filter_map(|line| {
            let fields: Vec<&str> = line.split_whitespace().collect();
            (fields.get(1) == Some(&"FLOCK") && fields.get(5) == Some(&inode.as_str()))
                .then(|| fields.get(4)?.parse().ok())
                .flatten()
        })
        .collect();
    pids.sort_unstable();
    pids.dedup();
    pids
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::fd::AsRawFd;

    #[test]
    fn a_second_open_is_refused_with_the_pid_of_the_first() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("port");
        std::fs::write(&path, []).unwrap();
        let device = path.to_str().unwrap();
        let first = std::fs::File::open(&path).unwrap();
        lock_device(first.as_raw_fd(), device, true).unwrap();
        // flock locks belong to the open file, so a second open in the same process conflicts too.
        let second = std::fs::File::open(&path).unwrap();
        let refusal = lock_device(second.as_raw_fd(), device, true).unwrap_err();
        assert_eq!(
            refusal,
            format!(
                "the card is in use: {device} is locked by process {}",
                std::process::id()
            )
        );
        drop(first);
        assert!(lock_device(second.as_raw_fd(), device, true).is_ok());
        // No file was made beside the device.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn only_a_character_device_is_a_card_unless_a_file_is_allowed() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("thesis.tex");
        std::fs::write(&path, "precious").unwrap();
        let file = std::fs::File::open(&path).unwrap();
        let refusal = lock_device(file.as_raw_fd(), "thesis.tex", false).unwrap_err();
        assert!(
            refusal
                .starts_with("thesis.tex is an ordinary file, not the character device of a card"),
            "{refusal}"
        );
        let folder = std::fs::File::open(dir.path()).unwrap();
        assert!(lock_device(folder.as_raw_fd(), "d", true)
            .unwrap_err()
            .starts_with("d is a directory"));
        let null = std::fs::File::open("/dev/null").unwrap();
        assert!(lock_device(null.as_raw_fd(), "/dev/null", false).is_ok());
    }

    #[test]
    fn the_holders_are_read_from_the_kernels_table() {
        // /dev/null's own line, by its filesystem's numbers, among others; a waiter ("->") is no holder.
        let table = "1: POSIX  ADVISORY  WRITE 99 00:05:1034 0 EOF\n\
                     2: FLOCK  ADVISORY  WRITE 4242 00:05:1034 0 EOF\n\
                     2: -> FLOCK  ADVISORY  WRITE 4343 00:05:1034 0 EOF\n\
                     3: FLOCK  ADVISORY  WRITE 77 00:05:1035 0 EOF\n";
        assert_eq!(holders(table, libc::makedev(0, 5), 1034), vec![4242]);
    }
}
