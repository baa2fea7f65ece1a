//! Files an outsider may name (a `parameter_file`, a `trace_file`, a log for the
//! identification), read and written within bounds, so that no name makes a call hang,
//! exhaust memory or overwrite what it should not:
//! - [`read_text`] reads only a regular file (a FIFO, a device or a directory is refused with
//!   its kind named, and a FIFO is never waited on), at most a stated number of bytes, and
//!   only UTF-8 text;
//! - [`create_new`] creates a file that did not exist, without following a symbolic link, or,
//!   when the caller allows it, replaces an ordinary file (never a link, a device, a FIFO);
//! - [`replace_atomically`] writes a whole file through a new file beside it and a rename,
//!   so that no reader ever sees it half-written.
//!
//! What differs between platforms (the open flags, the kinds of file, which files this
//! process maps) is in the `platform` module at the end, one version for Unix and one for
//! Windows.

use std::fs::{File, OpenOptions};
use std::io::Read;
use std::path::Path;

/// Why a file was not read or created.
#[derive(Debug, thiserror::Error)]
pub enum FileError {
    #[error("cannot open it: {0}")]
    Open(std::io::Error),
    #[error("it is {0}, not an ordinary file")]
    Kind(&'static str),
    #[error("it has more than {limit} bytes, the most it may have")]
    TooLarge { limit: u64 },
    #[error("cannot read it: {0}")]
    Read(std::io::Error),
    #[error("cannot write it: {0}")]
    Write(std::io::Error),
    #[error("it is not UTF-8 text (the bytes from {offset} on)")]
    NotText { offset: usize },
    #[error("it exists already, and it is kept ({0})")]
    Exists(&'static str),
}

/// What a file type is, in words.
pub fn kind_name(kind: std::fs::FileType) -> &'static str {
    if kind.is_file() {
        "an ordinary file"
    } else if kind.is_dir() {
        "a directory"
    } else if kind.is_symlink() {
        "a symbolic link"
    } else {
        platform::special_kind_name(kind)
    }
}

/// The text of the regular file at `path`, of at most `limit` bytes.
pub fn read_text(path: &Path, limit: u64) -> Result<String, FileError> {
    let file = platform::for_reading(OpenOptions::new().read(true))
        .open(path)
        .map_err(FileError::Open)?;
    let kind = file.metadata().map_err(FileError::Read)?.file_type();
    if !kind.is_file() {
        return Err(FileError::Kind(kind_name(kind)));
    }
    let mut bytes = Vec::new();
    file.take(limit + 1)
        .read_to_end(&mut bytes)
        .map_err(FileError::Read)?;
    if bytes.len() as u64 > limit {
        return Err(FileError::TooLarge { limit });
    }
    String::from_utf8(bytes).map_err(|e| FileError::NotText {
        offset: e.utf8_error().valid_up_to(),
    })
}

/// A new file at `path` for writing (on Unix with mode 0666 less the umask). It must not
/// exist, unless `replace` allows an ordinary file there to be truncated (never one this
/// process has mapped, such as a loaded library: truncating it would crash the process); a
/// symbolic link at `path` is never followed.
pub fn create_new(path: &Path, replace: bool) -> Result<File, FileError> {
    let mut options = OpenOptions::new();
    platform::for_creating(options.write(true));
    match options.clone().create_new(true).open(path) {
        Ok(file) => Ok(file),
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            let kind = std::fs::symlink_metadata(path)
                .map_err(FileError::Open)?
                .file_type();
            if !kind.is_file() {
                return Err(FileError::Kind(kind_name(kind)));
            }
            if !replace {
                return Err(FileError::Exists("name a new file, or allow replacing it"));
            }
            let file = options.open(path).map_err(FileError::Open)?;
            if platform::mapped_here(&file.metadata().map_err(FileError::Read)?) {
                return Err(FileError::Exists(
                    "this process has it mapped, a loaded library perhaps",
                ));
            }
            file.set_len(0).map_err(FileError::Read)?;
            Ok(file)
        }
        Err(e) => Err(FileError::Open(e)),
    }
}

/// Writes `bytes` as the file `path`: into a new file beside it (`.<name>.<pid>.partial`),
/// synced, then renamed over `path`. A symbolic link at `path` is replaced, not followed.
pub fn replace_atomically(path: &Path, bytes: &[u8]) -> Result<(), FileError> {
    use std::io::Write;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let partial = path.with_file_name(format!(".{name}.{}.partial", std::process::id()));
    let mut file = create_new(&partial, true)?;
    let written = file
        .write_all(bytes)
        .and_then(|()| file.sync_all())
        .and_then(|()| std::fs::rename(&partial, path));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&partial);
        return Err(FileError::Write(e));
    }
    Ok(())
}

#[cfg(unix)]
pub use platform::proc_device;

#[cfg(unix)]
mod platform {
    use std::fs::{FileType, Metadata, OpenOptions};
    use std::os::unix::fs::{FileTypeExt, MetadataExt, OpenOptionsExt};

    /// Opening a FIFO would otherwise wait for a writer.
    pub fn for_reading(options: &mut OpenOptions) -> &mut OpenOptions {
        options.custom_flags(libc::O_NONBLOCK)
    }

    /// A symbolic link is not followed, and a FIFO is not waited on.
    pub fn for_creating(options: &mut OpenOptions) -> &mut OpenOptions {
        options.custom_flags(libc::O_NOFOLLOW | libc::O_NONBLOCK)
    }

    pub fn special_kind_name(kind: FileType) -> &'static str {
        if kind.is_fifo() {
            "a named pipe (FIFO)"
        } else if kind.is_socket() {
            "a socket"
        } else if kind.is_block_device() {
            "a block device"
        } else if kind.is_char_device() {
            "a character device"
        } else {
            "of an unknown kind"
        }
    }

    /// A device number as the kernel's tables in `/proc` write it (`/proc/locks`,
    /// `/proc/self/maps`): `major:minor` in hex.
    pub fn proc_device(dev: u64) -> String {
        format!("{:02x}:{:02x}", libc::major(dev), libc::minor(dev))
    }

    /// Whether the file of `metadata` is mapped into this process (`/proc/self/maps`: the
    /// device, then the inode).
    pub fn mapped_here(metadata: &Metadata) -> bool {
        let device = proc_device(metadata.dev());
        let inode = metadata.ino().to_string();
        std::fs::read_to_string("/proc/self/maps").is_ok_and(|maps| {
            maps.lines().any(|line| {
                let fields: Vec<&str> = line.split_whitespace().collect();
                fields.get(3) == Some(&device.as_str()) && fields.get(4) == Some(&inode.as_str())
            })
        })
    }
}

#[cfg(windows)]
mod platform {
    use std::fs::{FileType, Metadata, OpenOptions};
    use std::os::windows::fs::OpenOptionsExt;

    /// Windows opens no FIFO by a file's name. `FILE_FLAG_BACKUP_SEMANTICS` lets a
    /// directory be opened too, so that it is refused as a directory, not with "access
    /// denied" (an ordinary file opens as without it).
    pub fn for_reading(options: &mut OpenOptions) -> &mut OpenOptions {
        const FILE_FLAG_BACKUP_SEMANTICS: u32 = 0x0200_0000;
        options.custom_flags(FILE_FLAG_BACKUP_SEMANTICS)
    }

    /// `FILE_FLAG_OPEN_REPARSE_POINT`: a symbolic link (a reparse point) is opened itself,
    /// not followed, so that `create_new` finds it there and refuses it.
    pub fn for_creating(options: &mut OpenOptions) -> &mut OpenOptions {
        const FILE_FLAG_OPEN_REPARSE_POINT: u32 = 0x0020_0000;
        options.custom_flags(FILE_FLAG_OPEN_REPARSE_POINT)
    }

    pub fn special_kind_name(_kind: FileType) -> &'static str {
        "of an unknown kind (a device or a pipe)"
    }

    /// Windows refuses to truncate a file that a process has mapped (a loaded library): the
    /// open or the truncation fails with a sharing violation, so nothing need be asked.
    pub fn mapped_here(_metadata: &Metadata) -> bool {
        false
    }
}

#[cfg(all(test, unix))]
mod tests {
    use super::*;

    #[test]
    fn only_a_regular_file_of_text_within_the_limit_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.json");
        std::fs::write(&path, "{\"a\": 1}").unwrap();
        assert_eq!(read_text(&path, 8).unwrap(), "{\"a\": 1}");
        assert_eq!(
            read_text(&path, 7).unwrap_err().to_string(),
            "it has more than 7 bytes, the most it may have"
        );
        std::fs::write(&path, b"ok \xff\xfe").unwrap();
        assert_eq!(
            read_text(&path, 100).unwrap_err().to_string(),
            "it is not UTF-8 text (the bytes from 3 on)"
        );
        assert_eq!(
            read_text(dir.path(), 100).unwrap_err().to_string(),
            "it is a directory, not an ordinary file"
        );
        assert_eq!(
            read_text(Path::new("/dev/zero"), 100)
                .unwrap_err()
                .to_string(),
            "it is a character device, not an ordinary file"
        );
        let fifo = dir.path().join("fifo");
        let name = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid C string.
        assert_eq!(unsafe { libc::mkfifo(name.as_ptr(), 0o600) }, 0);
        // Returns at once, with no writer on the other end.
        assert_eq!(
            read_text(&fifo, 100).unwrap_err().to_string(),
            "it is a named pipe (FIFO), not an ordinary file"
        );
        assert!(read_text(&dir.path().join("missing"), 100)
            .unwrap_err()
            .to_string()
            .starts_with("cannot open it: "));
    }

    #[test]
    fn a_new_file_replaces_nothing_and_follows_no_link() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("thesis.tex");
        std::fs::write(&victim, "precious").unwrap();
        let error = create_new(&victim, false).unwrap_err().to_string();
        assert_eq!(
            error,
            "it exists already, and it is kept (name a new file, or allow replacing it)"
        );
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        let link = dir.path().join("trace.csv");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        for replace in [false, true] {
            assert_eq!(
                create_new(&link, replace).unwrap_err().to_string(),
                "it is a symbolic link, not an ordinary file"
            );
        }
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        // Allowed, an ordinary file is replaced; a new name is simply created.
        use std::io::Write;
        writeln!(create_new(&victim, true).unwrap(), "new").unwrap();
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "new\n");
        assert!(create_new(&dir.path().join("fresh.csv"), false).is_ok());
    }

    #[test]
    fn a_whole_file_replaces_the_name_and_never_its_link_target() {
        let dir = tempfile::tempdir().unwrap();
        let victim = dir.path().join("victim");
        std::fs::write(&victim, "precious").unwrap();
        let link = dir.path().join("narmax_plant.json");
        std::os::unix::fs::symlink(&victim, &link).unwrap();
        replace_atomically(&link, b"{}").unwrap();
        assert_eq!(std::fs::read_to_string(&link).unwrap(), "{}");
        assert!(!std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&victim).unwrap(), "precious");
        // Nothing is left beside it; a folder that cannot be written is named.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
        assert!(
            replace_atomically(&dir.path().join("missing/x.json"), b"{}")
                .unwrap_err()
                .to_string()
                .starts_with("cannot open it")
        );
    }

    #[test]
    fn a_mapped_file_is_never_replaced() {
        // A private copy of a file this process maps, as a loaded library is.
        let dir = tempfile::tempdir().unwrap();
        let copy = dir.path().join("library.so");
        std::fs::write(&copy, vec![7u8; 4096]).unwrap();
        let file = File::open(&copy).unwrap();
        // SAFETY: a private read-only mapping of an open file, unmapped below.
        let map = unsafe {
            libc::mmap(
                std::ptr::null_mut(),
                4096,
                libc::PROT_READ,
                libc::MAP_PRIVATE,
                std::os::fd::AsRawFd::as_raw_fd(&file),
                0,
            )
        };
        assert_ne!(map, libc::MAP_FAILED);
        let error = create_new(&copy, true).unwrap_err().to_string();
        assert_eq!(error, "it exists already, and it is kept (this process has it mapped, a loaded library perhaps)");
        assert_eq!(std::fs::metadata(&copy).unwrap().len(), 4096);
        // SAFETY: the mapping made above.
        unsafe { libc::munmap(map, 4096) };
    }
}
