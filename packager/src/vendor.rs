//! npm packages vendored into an FMU's `resources/` by `cargo xtask package`, never fetched
//! at run time: `npm pack <name>@<version>` into a cache under the target folder, the
//! tarball checked against the registry's pinned sha512 `integrity`, the wanted files read
//! out of it. The same pin gives the same bytes, so the package stays reproducible.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use base64::Engine;
use sha2::{Digest, Sha512};

/// A pinned npm package and the files an FMU takes from it.
pub struct NpmPackage {
    pub name: &'static str,
    pub version: &'static str,
    /// The registry's `dist.integrity` of the tarball (`npm view <name>@<version> dist.integrity`).
    pub integrity: &'static str,
    /// (name in `resources/`, path in the tarball).
    pub files: &'static [(&'static str, &'static str)],
}

#[derive(Debug, thiserror::Error)]
pub enum VendorError {
    #[error("npm is needed to vendor {spec} into the FMU's resources and cannot be run ({source}): install Debian's npm, or put {tarball} (integrity {integrity}) there by hand")]
    NoNpm {
        spec: String,
        tarball: PathBuf,
        integrity: &'static str,
        source: std::io::Error,
    },
    #[error(
        "`npm pack {spec}` failed ({status}); is the npm registry reachable? npm said: {stderr}"
    )]
    Pack {
        spec: String,
        status: String,
        stderr: String,
    },
    #[error("{tarball}: its sha512 integrity is {actual}, not the pinned {expected}: the download is damaged, or the pin is wrong")]
    Integrity {
        tarball: PathBuf,
        actual: String,
        expected: &'static str,
    },
    #[error("{tarball} has no {path}")]
    MissingFile {
        tarball: PathBuf,
        path: &'static str,
    },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
}

/// Where the tarballs are kept: `$CARGO_TARGET_DIR/npm`, or `target/npm` in the workspace.
pub fn cache_folder(root: &Path) -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map_or_else(|| root.join("target"), PathBuf::from)
        .join("npm")
}

impl NpmPackage {
    fn spec(&self) -> String {
        format!("{}@{}", self.name, self.version)
    }

    /// The file name `npm pack` gives the tarball (`@scope/name` becomes `scope-name`).
    fn tarball_name(&self) -> String {
        format!(
            "{}-{}.tgz",
            self.name.trim_start_matches('@').replace('/', "-"),
            self.version
        )
    }

    fn checked(&self, tarball: &Path) -> Result<Vec<u8>, VendorError> {
        let bytes = std::fs::read(tarball).map_err(|source| VendorError::Io {
            path: tarball.to_owned(),
            source,
        })?;
        let actual = format!(
            "sha512-{}",
            base64::engine::general_purpose::STANDARD.encode(Sha512::digest(&bytes))
        );
        if actual != self.integrity {
            return Err(VendorError::Integrity {
                tarball: tarball.to_owned(),
                actual,
                expected: self.integrity,
            });
        }
        Ok(bytes)
    }

    fn pack(&self, cache: &Path, tarball: &Path) -> Result<(), VendorError> {
        std::fs::create_dir_all(cache).map_err(|source| VendorError::Io {
            path: cache.to_owned(),
            source,
        })?;
        let output = Command::new("npm")
            .args([
                "pack",
                &self.spec(),
                "--silent",
                "--ignore-scripts",
                "--pack-destination",
            ])
            .arg(cache)
            .output()
            .map_err(|source| VendorError::NoNpm {
                spec: self.spec(),
                tarball: tarball.to_owned(),
                integrity: self.integrity,
                source,
            })?;
        if !output.status.success() {
            let stderr = String::from_utf8_lossy(&output.stderr).trim().to_owned();
            return Err(VendorError::Pack {
                spec: self.spec(),
                status: output.status.to_string(),
                stderr,
            });
        }
        Ok(())
    }

    /// The tarball's bytes, checked: from the cache, or packed from the registry into it
    /// (again, once, if the cached one does not match).
    fn tarball(&self, cache: &Path) -> Result<(PathBuf, Vec<u8>), VendorError> {
        let tarball = cache.join(self.tarball_name());
        if let Ok(bytes) = self.checked(&tarball) {
            return Ok((tarball, bytes));
        }
        let _ = std::fs::remove_file(&tarball);
        self.pack(cache, &tarball)?;
        let bytes = self.checked(&tarball)?;
        Ok((tarball, bytes))
    }

    /// The wanted files, as (name in `resources/`, bytes), in the order of `files`.
    pub fn vendor(&self, cache: &Path) -> Result<Vec<(String, Vec<u8>)>, VendorError> {
        let (tarball, bytes) = self.tarball(cache)?;
        let io = |source| VendorError::Io {
            path: tarball.clone(),
            source,
        };
        let mut found: Vec<Option<Vec<u8>>> = vec![None; self.files.len()];
        let mut archive = tar::Archive::new(flate2::read::GzDecoder::new(bytes.as_slice()));
        for entry in archive.entries().map_err(io)? {
            let mut entry = entry.map_err(io)?;
            let path = entry.path().map_err(io)?.to_string_lossy().into_owned();
            if let Some(i) = self.files.iter().position(|(_, inside)| *inside == path) {
                let mut content = Vec::new();
                entry.read_to_end(&mut content).map_err(io)?;
                found[i] = Some(content);
            }
        }
        self.files
            .iter()
            .zip(found)
            .map(|(&(name, path), content)| {
                content
                    .map(|c| (name.to_owned(), c))
                    .ok_or_else(|| VendorError::MissingFile {
                        tarball: tarball.clone(),
                        path,
                    })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A gzipped tarball holding `package/a.txt` = "alpha", and its integrity computed by
    /// the `openssl dgst -sha512 -binary | base64` recipe, independently of `checked`.
    fn fixture(dir: &Path) -> (PathBuf, String) {
        let mut builder = tar::Builder::new(flate2::write::GzEncoder::new(
            Vec::new(),
            flate2::Compression::default(),
        ));
        let mut header = tar::Header::new_gnu();
        header.set_size(5);
        header.set_cksum();
        builder
            .append_data(&mut header, "package/a.txt", &b"alpha"[..])
            .unwrap();
        let bytes = builder.into_inner().unwrap().finish().unwrap();
        let path = dir.join("fixture-1.0.0.tgz");
        std::fs::write(&path, &bytes).unwrap();
        let digest = Command::new("sh")
            .arg("-c")
            .arg(format!(
                "openssl dgst -sha512 -binary {} | base64 -w0",
                path.display()
            ))
            .output()
            .unwrap();
        (
            path,
            format!("sha512-{}", String::from_utf8(digest.stdout).unwrap()),
        )
    }

    #[test]
    fn a_cached_tarball_with_the_pinned_integrity_is_used_and_read() {
        let dir = tempfile::tempdir().unwrap();
        let (_, integrity) = fixture(dir.path());
        let integrity: &'static str = Box::leak(integrity.into_boxed_str());
        let package = NpmPackage {
            name: "fixture",
            version: "1.0.0",
            integrity,
            files: &[("a.txt", "package/a.txt")],
        };
        assert_eq!(
            package.vendor(dir.path()).unwrap(),
            vec![("a.txt".to_owned(), b"alpha".to_vec())]
        );
        let missing = NpmPackage {
            files: &[("b.txt", "package/b.txt")],
            ..package
        };
        assert!(matches!(
            missing.vendor(dir.path()),
            Err(VendorError::MissingFile {
                path: "package/b.txt",
                ..
            })
        ));
    }

    #[test]
    fn a_tarball_that_does_not_match_its_pin_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let (path, _) = fixture(dir.path());
        let package = NpmPackage {
            name: "fixture",
            version: "1.0.0",
            integrity: "sha512-AAAA",
            files: &[],
        };
        assert!(matches!(
            package.checked(&path),
            Err(VendorError::Integrity {
                expected: "sha512-AAAA",
                ..
            })
        ));
    }
}
