//! `fmuResourceLocation`: the `file:` URI of the unzipped `resources/` folder, as a path.

use std::path::PathBuf;

/// Why a resource location could not be turned into a path.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LocationError {
    #[error("fmuResourceLocation {0:?} is not a file: URI")]
    NotFileUri(String),
    #[error("fmuResourceLocation {0:?} names a remote host; only local files are supported")]
    RemoteHost(String),
    #[error("fmuResourceLocation {0:?} has a malformed percent escape")]
    BadEscape(String),
    #[error("fmuResourceLocation {0:?} does not decode to UTF-8")]
    NotUtf8(String),
}

/// Decodes `file:///a/b%20c/`, `file:/a/b`, `file://localhost/a/b` to `/a/b c/` etc.
pub fn resource_path(uri: &str) -> Result<PathBuf, LocationError> {
    let rest = uri
        .strip_prefix("file:")
        .or_else(|| uri.strip_prefix("FILE:"))
        .ok_or_else(|| LocationError::NotFileUri(uri.to_owned()))?;
    let path = match rest.strip_prefix("//") {
        Some(authority_and_path) => {
            let slash = authority_and_path.find('/').unwrap_or(authority_and_path.len());
            let (host, path) = authority_and_path.split_at(slash);
            if !(host.is_empty() || host.eq_ignore_ascii_case("localhost")) {
                return Err(LocationError::RemoteHost(uri.to_owned()));
            }
            path
        }
        None => rest,
    };
    let bytes = percent_decode(path).ok_or_else(|| LocationError::BadEscape(uri.to_owned()))?;
    let text = String::from_utf8(bytes).map_err(|_| LocationError::NotUtf8(uri.to_owned()))?;
    Ok(PathBuf::from(text))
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

    #[test]
    fn decodes_the_usual_forms() {
        assert_eq!(resource_path("file:///tmp/a%20b/resources/").unwrap(), PathBuf::from("/tmp/a b/resources/"));
        assert_eq!(resource_path("file:/tmp/x").unwrap(), PathBuf::from("/tmp/x"));
        assert_eq!(resource_path("file://localhost/tmp/x").unwrap(), PathBuf::from("/tmp/x"));
        assert_eq!(resource_path("file:///tmp/%C3%A9t%C3%A9").unwrap(), PathBuf::from("/tmp/été"));
    }

    #[test]
    fn refuses_what_is_not_a_local_file_uri() {
        assert!(matches!(resource_path("/tmp/x"), Err(LocationError::NotFileUri(_))));
        assert!(matches!(resource_path("http://host/x"), Err(LocationError::NotFileUri(_))));
        assert!(matches!(resource_path("file://server/share"), Err(LocationError::RemoteHost(_))));
        assert!(matches!(resource_path("file:///tmp/%4"), Err(LocationError::BadEscape(_))));
        assert!(matches!(resource_path("file:///tmp/%zz"), Err(LocationError::BadEscape(_))));
        assert!(matches!(resource_path("file:///tmp/%ff"), Err(LocationError::NotUtf8(_))));
    }
}
