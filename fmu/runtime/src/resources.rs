//! `fmuResourceLocation`: the `file:` URI of the unzipped `resources/` folder, as a local
//! path of the platform the FMU runs on (RFC 8089, with its Appendix E for Windows; FMI 2.0,
//! section 2.1.5). One decoder serves both path styles, so that the Windows rules are
//! tested on Linux too.

use std::path::PathBuf;

/// Why a resource location could not be turned into a path.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LocationError {
    #[error("fmuResourceLocation {0:?} is not a file: URI")]
    NotFileUri(String),
    #[error("fmuResourceLocation {0:?} names a remote host, which this platform cannot open as a folder")]
    RemoteHost(String),
    #[error("fmuResourceLocation {0:?} has a malformed percent escape")]
    BadEscape(String),
    #[error("fmuResourceLocation {0:?} does not decode to UTF-8")]
    NotUtf8(String),
    #[error("fmuResourceLocation {0:?} names no folder")]
    NoPath(String),
    #[error("fmuResourceLocation {0:?} is not an absolute path")]
    NotAbsolute(String),
    #[error("fmuResourceLocation {0:?} decodes to a NUL byte")]
    Nul(String),
    #[error("fmuResourceLocation {0:?} escapes a path separator (%2F, or %5C on Windows), which no folder's name holds")]
    EscapedSeparator(String),
}

/// How the platform writes a local path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PathStyle {
    /// `/home/user/resources/`
    Unix,
    /// `C:\Users\user\resources\`, or a share `\\server\share\resources\`
    Windows,
}

impl PathStyle {
    pub const NATIVE: PathStyle = if cfg!(windows) {
        PathStyle::Windows
    } else {
        PathStyle::Unix
    };
}

/// The local folder of a resource location, for this platform.
pub fn resource_path(uri: &str) -> Result<PathBuf, LocationError> {
    local_path(uri, PathStyle::NATIVE).map(PathBuf::from)
}

/// Decodes a `file:` URI to a path in `style`. The forms real masters pass:
/// - Unix: `file:///tmp/a%20b/resources` (fmpy: pathlib's `as_uri`; fmusim adds a
///   trailing slash), `file:////tmp/a b/resources` (OMSimulator through fmi4c: `file:///`
///   and the path, unencoded), `file:/tmp/x`, `file://localhost/tmp/x`;
/// - Windows: `file:///C:/dir/resources` (fmpy; FMIL, so older OMSimulator, and FMIKit's
///   Simulink import through `UrlCreateFromPath`; fmusim with a trailing slash; fmi4c
///   unencoded), `file:/C:/dir/` (FMI 2.0's own example), `file://localhost/C:/dir`,
///   `file:C:/dir` and `file:///C|/dir` (RFC 8089, E.2), `file://C:/dir` (the drive where
///   the host would be, which some tools write), and a share as `file://server/share/dir`
///   (fmpy, FMIL) or `file:////server/share/dir` and `file://///server/share/dir` (fmi4c,
///   fmusim) (E.3).
///
/// The form is read before percent escapes are decoded, then the escapes (UTF-8); an
/// escaped separator is refused (it could make a share of a folder). The path must be absolute: on Unix from `/`, on
/// Windows a drive (`C:` alone is its root, `C:\`), a share, or rooted on the current
/// drive (`\dir`). A host other than `localhost` is a share on Windows and refused on
/// Unix; a NUL byte is refused. With or without a trailing slash, the path keeps what the
/// URI has.
pub fn local_path(uri: &str, style: PathStyle) -> Result<String, LocationError> {
    let rest = uri
        .get(..5)
        .filter(|scheme| scheme.eq_ignore_ascii_case("file:"))
        .map(|_| &uri[5..])
        .ok_or_else(|| LocationError::NotFileUri(uri.to_owned()))?;
    let (host, path) = match rest.strip_prefix("//") {
        Some(authority_and_path) => {
            let slash = authority_and_path
                .find('/')
                .unwrap_or(authority_and_path.len());
            let (host, path) = authority_and_path.split_at(slash);
            (
                if host.eq_ignore_ascii_case("localhost") {
                    ""
                } else {
                    host
                },
                path,
            )
        }
        None => ("", rest),
    };
    if host.is_empty() && path.is_empty() {
        return Err(LocationError::NoPath(uri.to_owned()));
    }
    let lower = rest.to_ascii_lowercase();
    if lower.contains("%2f") || (style == PathStyle::Windows && lower.contains("%5c")) {
        return Err(LocationError::EscapedSeparator(uri.to_owned()));
    }
    let decode = |text: &str| {
        let bytes = percent_decode(text).ok_or_else(|| LocationError::BadEscape(uri.to_owned()))?;
        if bytes.contains(&0) {
            return Err(LocationError::Nul(uri.to_owned()));
        }
        String::from_utf8(bytes).map_err(|_| LocationError::NotUtf8(uri.to_owned()))
    };
    let not_absolute = || LocationError::NotAbsolute(uri.to_owned());
    match style {
        PathStyle::Unix if !host.is_empty() => Err(LocationError::RemoteHost(uri.to_owned())),
        PathStyle::Unix if !path.starts_with('/') => Err(not_absolute()),
        PathStyle::Unix => decode(path),
        PathStyle::Windows => {
            let windows = if let Some(drive) =
                drive_path(&format!("{host}{path}")).filter(|_| is_drive(host))
            {
                decode(&drive)?
            } else if !host.is_empty() {
                format!("//{}{}", decode(host)?, decode(path)?)
            } else if let Some(share) = path.strip_prefix("//") {
                // file:////server/share (E.3.2), and file://///server/share.
                format!("//{}", decode(share.trim_start_matches('/'))?)
            } else if let Some(drive) = drive_path(path) {
                decode(&drive)?
            } else if path.starts_with('/') {
                decode(path)?
            } else {
                return Err(not_absolute());
            };
            Ok(windows.replace('/', "\\"))
        }
    }
}

/// Whether an authority is a drive letter (`C:` or `C|`) where a host would be.
fn is_drive(host: &str) -> bool {
    let bytes = host.as_bytes();
    bytes.len() == 2 && bytes[0].is_ascii_alphabetic() && (bytes[1] == b':' || bytes[1] == b'|')
}

/// `/C:/dir`, `C:/dir` or `/C|/dir` as `C:/dir`, and a drive alone as its root `C:/`;
/// `None` when the path has no drive letter.
fn drive_path(path: &str) -> Option<String> {
    let bare = path.strip_prefix('/').unwrap_or(path);
    let (drive, after) = (bare.get(..2)?, &bare[2..]);
    let is_drive = is_drive(drive) && (after.is_empty() || after.starts_with('/'));
    is_drive.then(|| {
        format!(
            "{}:{}",
            &drive[..1],
            if after.is_empty() { "/" } else { after }
        )
    })
}

fn percent_decode(text: &str) -> Option<Vec<u8>> {
    let bytes = text.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = std::str::from_utf8(bytes.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use PathStyle::{Unix, Windows};

    fn unix(uri: &str) -> String {
        local_path(uri, Unix).unwrap()
    }

    fn windows(uri: &str) -> String {
        local_path(uri, Windows).unwrap()
    }

    #[test]
    fn decodes_the_unix_forms() {
        // fmpy (pathlib's as_uri, no trailing slash), fmusim (a trailing slash).
        assert_eq!(
            unix("file:///tmp/tmpab12/resources"),
            "/tmp/tmpab12/resources"
        );
        assert_eq!(unix("file:///tmp/a%20b/resources/"), "/tmp/a b/resources/");
        assert_eq!(unix("file:/tmp/x"), "/tmp/x");
        assert_eq!(unix("file://localhost/tmp/x"), "/tmp/x");
        assert_eq!(unix("FILE:///tmp/x"), "/tmp/x");
        assert_eq!(unix("file:///tmp/%C3%A9t%C3%A9"), "/tmp/été");
        // fmi4c (OMSimulator): file:/// + a path that starts with /, spaces not encoded.
        assert_eq!(unix("file:////tmp/a b/resources"), "//tmp/a b/resources");
        // A folder named like a drive is an ordinary Unix folder.
        assert_eq!(unix("file:///C:/dir"), "/C:/dir");
    }

    #[test]
    fn decodes_the_windows_forms() {
        // fmusim.exe: file:/// + the path with / for \, percent-encoded, a trailing slash.
        assert_eq!(
            windows("file:///C:/users/me/Temp/fmu1A2B.tmp/resources/"),
            r"C:\users\me\Temp\fmu1A2B.tmp\resources\"
        );
        // fmpy's pathlib as_uri: no trailing slash; a space and a non-ASCII letter encoded.
        assert_eq!(
            windows("file:///C:/Users/me/tmp%20dir/%C3%A9/resources"),
            r"C:\Users\me\tmp dir\é\resources"
        );
        assert_eq!(windows("file:/C:/dir/"), r"C:\dir\");
        assert_eq!(
            windows("file://localhost/D:/dir/resources"),
            r"D:\dir\resources"
        );
        // fmi4c (OMSimulator): spaces and UTF-8 bytes as they are; FMIL and FMIKit
        // (UrlCreateFromPath): %20 for a space, no trailing slash.
        assert_eq!(
            windows("file:///C:/a b/été/resources"),
            r"C:\a b\été\resources"
        );
        assert_eq!(
            windows("file:///C:/Documents%20and%20Settings/fmu/resources"),
            r"C:\Documents and Settings\fmu\resources"
        );
        // RFC 8089, E.2: the drive letter right after the scheme, or with a bar.
        assert_eq!(windows("file:c:/path/to/file"), r"c:\path\to\file");
        assert_eq!(windows("file:///c|/path"), r"c:\path");
        assert_eq!(windows("file:///C:"), "C:\\");
        // The drive where the host would be.
        assert_eq!(windows("file://C:/dir/resources"), r"C:\dir\resources");
        assert_eq!(windows("file://c|/dir"), r"c:\dir");
        // Shares, E.3: the host in the authority, or in the path after four or five slashes.
        assert_eq!(
            windows("file://server/share/fmu/resources/"),
            r"\\server\share\fmu\resources\"
        );
        assert_eq!(windows("file:////server/share/fmu"), r"\\server\share\fmu");
        assert_eq!(windows("file://///server/share/fmu"), r"\\server\share\fmu");
        // Wine maps / to drive Z:; a path without a drive stays rooted on the current one.
        assert_eq!(
            windows("file:///Z:/tmp/x/resources/"),
            r"Z:\tmp\x\resources\"
        );
        assert_eq!(windows("file:///tmp/x"), r"\tmp\x");
    }

    #[test]
    fn refuses_what_is_not_a_local_folder_naming_the_uri() {
        for style in [Unix, Windows] {
            assert_eq!(
                local_path("/tmp/x", style),
                Err(LocationError::NotFileUri("/tmp/x".into()))
            );
            assert_eq!(
                local_path(r"C:\dir", style),
                Err(LocationError::NotFileUri(r"C:\dir".into()))
            );
            assert!(matches!(
                local_path("http://host/x", style),
                Err(LocationError::NotFileUri(_))
            ));
            assert_eq!(
                local_path("file:", style),
                Err(LocationError::NoPath("file:".into()))
            );
            assert_eq!(
                local_path("file://localhost", style),
                Err(LocationError::NoPath("file://localhost".into()))
            );
            assert!(matches!(
                local_path("file:///tmp/%4", style),
                Err(LocationError::BadEscape(_))
            ));
            assert!(matches!(
                local_path("file:///tmp/%zz", style),
                Err(LocationError::BadEscape(_))
            ));
            assert!(matches!(
                local_path("file:///tmp/%ff", style),
                Err(LocationError::NotUtf8(_))
            ));
        }
        for style in [Unix, Windows] {
            // Relative paths, and a NUL byte anywhere.
            assert_eq!(
                local_path("file:relative/dir", style),
                Err(LocationError::NotAbsolute("file:relative/dir".into()))
            );
            assert!(matches!(
                local_path("file:///tmp/a%00b", style),
                Err(LocationError::Nul(_))
            ));
        }
        assert_eq!(
            local_path("file:C:dir", Windows),
            Err(LocationError::NotAbsolute("file:C:dir".into()))
        );
        // An escaped separator could make a share of a folder: refused.
        assert!(matches!(
            local_path("file:///%2F%2Fhost/share", Windows),
            Err(LocationError::EscapedSeparator(_))
        ));
        assert!(matches!(
            local_path("file:///C:/a%5cb", Windows),
            Err(LocationError::EscapedSeparator(_))
        ));
        assert!(matches!(
            local_path("file:///tmp/a%2Fb", Unix),
            Err(LocationError::EscapedSeparator(_))
        ));
        assert_eq!(unix("file:///tmp/a%5Cb"), r"/tmp/a\b");
        let error = local_path("file://server/share", Unix).unwrap_err();
        assert_eq!(error.to_string(), "fmuResourceLocation \"file://server/share\" names a remote host, which this platform cannot open as a folder");
    }
}
