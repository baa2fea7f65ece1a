//! The factory's generated parameter files (the identified models and the controllers
//! designed on them), kept under `target/design-cache/<key>/` so that `cargo xtask package`
//! with nothing changed does not identify and design again. Both are pure functions of
//! their inputs: the heating plant's parameter file, the paper's NARMAX file, and the code
//! that computes them, every setting and seed of which is compiled into the `xtask`
//! executable. The key is a SHA-256 of the executable's bytes and of each input file's
//! name and bytes, so a change of any of them gives another key and a fresh computation.
//! `--fresh` computes again whatever the cache holds.

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::fmus::{Parameters, FMUS};
use crate::identified::{HEATING_PLANT, PAPER_NARMAX};
use crate::package::{Generated, PackageError};

/// The files, from the workspace root, that the generated parameter files are computed from.
pub const INPUTS: [&str; 2] = [HEATING_PLANT, PAPER_NARMAX];

/// The key of `inputs` (from `root`) computed by the executable `code`.
pub fn key(code: &Path, root: &Path, inputs: &[&str]) -> std::io::Result<String> {
    let mut hash = Sha256::new();
    hash.update(std::fs::read(code)?);
    for input in inputs {
        let bytes = std::fs::read(root.join(input))?;
        hash.update((input.len() as u64).to_le_bytes());
        hash.update(input.as_bytes());
        hash.update((bytes.len() as u64).to_le_bytes());
        hash.update(bytes);
    }
    Ok(hash.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn folder(root: &Path, key: &str) -> PathBuf {
    let target =
        std::env::var_os("CARGO_TARGET_DIR").map_or_else(|| root.join("target"), PathBuf::from);
    target.join("design-cache").join(key)
}

/// The cargo packages whose parameter files are generated.
fn generated_packages() -> impl Iterator<Item = &'static str> {
    FMUS.iter()
        .filter(|fmu| matches!(fmu.parameters, Parameters::Generated(_)))
        .map(|fmu| fmu.package)
}

/// Every generated file from the cache of `key`, or `None` if one is missing.
fn load(folder: &Path) -> Option<Generated> {
    generated_packages()
        .map(|package| {
            std::fs::read_to_string(folder.join(format!("{package}.json")))
                .ok()
                .map(|text| (package, text))
        })
        .collect()
}

fn store(folder: &Path, generated: &Generated) -> Result<(), PackageError> {
    std::fs::create_dir_all(folder).map_err(|source| PackageError::Io {
        path: folder.to_owned(),
        source,
    })?;
    for (package, text) in generated {
        let path = folder.join(format!("{package}.json"));
        files::replace_atomically(&path, text.as_bytes())
            .map_err(|source| PackageError::File { path, source })?;
    }
    Ok(())
}

/// The generated parameter files: from the cache when it holds them for today's inputs
/// and `fresh` is not asked, else computed by `compute` and kept for next time.
pub fn cached_or_computed(
    root: &Path,
    fresh: bool,
    compute: impl FnOnce() -> Result<Generated, PackageError>,
) -> Result<Generated, PackageError> {
    let code = std::env::current_exe().map_err(|source| PackageError::Io {
        path: "the xtask executable".into(),
        source,
    })?;
    let key = key(&code, root, &INPUTS).map_err(|source| PackageError::Io {
        path: code.clone(),
        source,
    })?;
    let folder = folder(root, &key);
    if !fresh {
        if let Some(generated) = load(&folder) {
            println!("identified models and designed controllers: from the cache ({}; --fresh computes them again)", folder.display());
            return Ok(generated);
        }
    }
    println!(
        "identifying the heating plant and designing the controllers (kept in {})",
        folder.display()
    );
    let generated = compute()?;
    store(&folder, &generated)?;
    Ok(generated)
}

#[cfg(test)]
mod tests {
    use super::key;

    #[test]
    fn a_change_of_any_input_or_of_the_code_changes_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, text: &str| std::fs::write(dir.path().join(name), text).unwrap();
        write("code", "the executable");
        write("plant.json", "{\"C\": 50}");
        write("paper.json", "{}");
        let inputs = ["plant.json", "paper.json"];
        let code = dir.path().join("code");
        let first = key(&code, dir.path(), &inputs).unwrap();
        assert_eq!(first.len(), 64);
        assert_eq!(
            key(&code, dir.path(), &inputs).unwrap(),
            first,
            "the same inputs, the same key"
        );
        write("plant.json", "{\"C\": 51}");
        let plant_changed = key(&code, dir.path(), &inputs).unwrap();
        assert_ne!(plant_changed, first);
        write("plant.json", "{\"C\": 50}");
        write("paper.json", "{ }");
        assert_ne!(key(&code, dir.path(), &inputs).unwrap(), first);
        write("paper.json", "{}");
        write("code", "the executable, rebuilt");
        assert_ne!(key(&code, dir.path(), &inputs).unwrap(), first);
        write("code", "the executable");
        assert_eq!(
            key(&code, dir.path(), &inputs).unwrap(),
            first,
            "back to the first inputs, back to the first key"
        );
        // Where one file's bytes end and the next name begins is part of the hash.
        write("plant.json", "{\"C\": 50}paper.json");
        write("paper.json", "");
        assert_ne!(key(&code, dir.path(), &inputs).unwrap(), first);
    }
}
