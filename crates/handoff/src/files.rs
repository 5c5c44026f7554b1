//! The file edges: the detections of the requested scenes, and writing an export.

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

use arrow_array::types::{Float32Type, UInt32Type, UInt64Type};
use tessera_core::{ClassVocabulary, RotatedBox};
use tessera_schema::Table;
use tessera_store::{StoreError, TableReadError, layout, read_rows, write_atomic};

use crate::{Detection, OutFile};

/// The detections of `scenes` under model `model_version` in the datasets `data` (their
/// `detections/model=<version>/` files), by scene, each scene's in file order. A dataset
/// with no detections of that model is an error (the batch was not selected from it).
pub fn read_detections(
    data: &[PathBuf],
    model_version: &str,
    classes: &ClassVocabulary,
    scenes: &BTreeSet<u64>,
) -> Result<BTreeMap<u64, Vec<Detection>>, TableReadError> {
    let mut out: BTreeMap<u64, Vec<Detection>> = BTreeMap::new();
    for d in data {
        let dir = d.join(layout::table_dir(Table::Detections));
        let parts: Vec<PathBuf> = layout::partitions(&dir, layout::MODEL_KEY)?
            .into_iter()
            .filter(|(v, _)| v == model_version)
            .map(|(_, p)| p)
            .collect();
        if parts.is_empty() {
            return Err(TableReadError::Io {
                action: "finding detections of the batch's model in",
                path: dir.join(format!("{}={model_version}", layout::MODEL_KEY)),
                source: std::io::ErrorKind::NotFound.into(),
            });
        }
        for part in parts {
            for path in layout::parquet_files_recursive(&part)? {
                let rows = read_rows(&path, |c, acc: &mut Vec<(u64, Detection)>| {
                    let id = c.prim::<UInt64Type>("scene_id")?;
                    let det = c.prim::<UInt32Type>("det_id")?;
                    let class = c
                        .batch()
                        .column_by_name("class")
                        .ok_or_else(|| c.invalid(0, "the class column is missing"))?;
                    let score = c.prim::<Float32Type>("score")?;
                    let f = |n| c.prim::<Float32Type>(n);
                    let (x, y, l, w, h) = (f("x")?, f("y")?, f("length")?, f("width")?, f("heading")?);
                    for i in 0..c.len() {
                        if !scenes.contains(&id.value(i)) {
                            continue;
                        }
                        let class = tessera_store::tables::labels::class_of(class.as_ref(), i, classes)
                            .map_err(|e| c.invalid(i, e))?;
                        let bbox =
                            RotatedBox::new(x.value(i), y.value(i), l.value(i), w.value(i), h.value(i))
                                .map_err(|e| c.invalid(i, e.to_string()))?;
                        let d = Detection { det_id: det.value(i), class, score: score.value(i), bbox };
                        acc.push((id.value(i), d));
                    }
                    Ok(())
                })?;
                for (s, d) in rows {
                    out.entry(s).or_default().push(d);
                }
            }
        }
    }
    Ok(out)
}

/// What writing an export did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Written {
    /// Files written.
    pub written: usize,
    /// Files already there with the same bytes (left alone).
    pub unchanged: usize,
}

/// Why an export could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file of the export already exists with other contents.
    #[error(
        "{path} exists with other contents (an export of another batch or format?); remove it or choose another --out"
    )]
    Exists {
        /// The file.
        path: PathBuf,
    },
    /// The file system refused.
    #[error(transparent)]
    Store(#[from] StoreError),
    /// An object store refused or failed.
    #[error(transparent)]
    Remote(#[from] tessera_store::RemoteError),
    /// `--out` is not a path or a supported URI.
    #[error("--out: {0}")]
    Location(#[from] tessera_store::LocationError),
    /// A directory could not be created or a file read.
    #[error("{action} {path}: {source}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The path.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// Writes `files` below `out`, each atomically; a file already there with the same bytes is
/// left alone (an identical rerun writes nothing), one with other bytes is refused before
/// anything is written.
pub fn write_export(out: &Path, files: &[OutFile]) -> Result<Written, WriteError> {
    write_all(
        files,
        |f| {
            let path = out.join(&f.path);
            match fs::read(&path) {
                Ok(old) => Ok(Some((old, path))),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
                Err(source) => Err(WriteError::Io { action: "reading", path, source }),
            }
        },
        |f| {
            let path = out.join(&f.path);
            let dir = tessera_store::dir_of(&path);
            fs::create_dir_all(&dir).map_err(|source| WriteError::Io {
                action: "creating",
                path: dir,
                source,
            })?;
            write_atomic(&path, &f.bytes)?;
            Ok(())
        },
    )
}

/// [`write_export`] into a local directory or an object store prefix (`s3://…`: each
/// object put-if-absent, with the same rule: same bytes left alone, other bytes refused
/// before anything is written).
pub fn write_export_at(out: &Path, files: &[OutFile]) -> Result<Written, WriteError> {
    let remote = match tessera_store::Location::of_path(out)? {
        tessera_store::Location::Local(dir) => return write_export(&dir, files),
        tessera_store::Location::Remote(r) => r,
    };
    write_all(
        files,
        |f| Ok(remote.get(&f.path)?.map(|old| (old.to_vec(), PathBuf::from(remote.url_of(&f.path))))),
        |f| {
            remote.put_new(&f.path, bytes::Bytes::from(f.bytes.clone())).map_err(|e| match e {
                tessera_store::RemoteError::Exists(url) => WriteError::Exists { path: PathBuf::from(url) },
                e => WriteError::Remote(e),
            })
        },
    )
}

/// The rule of both: every file checked first (`existing`: its bytes there and its name, if
/// any), then the missing ones written (`write`).
fn write_all(
    files: &[OutFile],
    existing: impl Fn(&OutFile) -> Result<Option<(Vec<u8>, PathBuf)>, WriteError>,
    mut write: impl FnMut(&OutFile) -> Result<(), WriteError>,
) -> Result<Written, WriteError> {
    let mut todo = Vec::new();
    let mut done = Written::default();
    for f in files {
        match existing(f)? {
            Some((old, _)) if old == f.bytes => done.unchanged += 1,
            Some((_, path)) => return Err(WriteError::Exists { path }),
            None => todo.push(f),
        }
    }
    for f in todo {
        write(f)?;
        done.written += 1;
    }
    Ok(done)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rerun_writes_nothing_and_other_contents_are_refused() {
        let out = std::env::temp_dir().join(format!("tessera-handoff-write-{}", std::process::id()));
        let _ = fs::remove_dir_all(&out);
        let file = |bytes: &[u8]| OutFile { path: "images/a.svg".into(), bytes: bytes.to_vec() };
        assert_eq!(write_export(&out, &[file(b"one")]).unwrap(), Written { written: 1, unchanged: 0 });
        assert_eq!(write_export(&out, &[file(b"one")]).unwrap(), Written { written: 0, unchanged: 1 });
        let e = write_export(&out, &[file(b"two")]).unwrap_err();
        assert!(matches!(&e, WriteError::Exists { path } if path.ends_with("images/a.svg")), "{e}");
        assert_eq!(fs::read(out.join("images/a.svg")).unwrap(), b"one", "nothing was written");
        let _ = fs::remove_dir_all(&out);
    }
}
