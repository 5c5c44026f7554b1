//! A dataset's class vocabulary: `<root>/_tessera/classes.json`.
//!
//! The aggregator records the vocabulary it scores with when it opens a dataset (and refuses
//! to add to a dataset recorded with another); readers take the class names of its tables
//! as names of this list (`det_entropy_by_class` is in its order). A dataset without the
//! file was written before the vocabulary was configurable and has the three default
//! classes.

use std::path::{Path, PathBuf};

use tessera_core::{ClassVocabulary, Domain, ErrorDomain, VocabularyMismatch};

use crate::StoreError;

/// The file, relative to the dataset root.
pub const CLASSES_FILE: &str = "_tessera/classes.json";

/// Why a dataset's vocabulary could not be read or recorded.
#[derive(Debug, thiserror::Error)]
pub enum DatasetClassesError {
    /// The file exists but cannot be read.
    #[error("reading {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a JSON list of valid class names.
    #[error("{}: not a class vocabulary (a JSON list of class names): {problem}", path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
    /// The dataset was recorded with another vocabulary.
    #[error(transparent)]
    Mismatch(#[from] VocabularyMismatch),
    /// Writing the file failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl ErrorDomain for DatasetClassesError {
    fn domain(&self) -> Domain {
        match self {
            DatasetClassesError::Io { .. } | DatasetClassesError::Store(_) => Domain::External,
            DatasetClassesError::Invalid { .. } | DatasetClassesError::Mismatch(_) => Domain::User,
        }
    }
}

/// The vocabulary recorded in dataset `root`: its `_tessera/classes.json`, or the default
/// three classes when the dataset has none (written before the file existed).
pub fn dataset_classes(root: &Path) -> Result<ClassVocabulary, DatasetClassesError> {
    let path = root.join(CLASSES_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(ClassVocabulary::default()),
        Err(source) => return Err(DatasetClassesError::Io { path, source }),
    };
    serde_json::from_str(&text).map_err(|e| DatasetClassesError::Invalid { path, problem: e.to_string() })
}

/// Records `classes` as dataset `root`'s vocabulary: writes the file (atomically) if the
/// dataset has none; `Ok` if it has the same; [`DatasetClassesError::Mismatch`] naming both
/// if it has another (a dataset without the file but with tables has the default three).
pub fn record_dataset_classes(root: &Path, classes: &ClassVocabulary) -> Result<(), DatasetClassesError> {
    let path = root.join(CLASSES_FILE);
    if path.exists() || has_tables(root) {
        let recorded = dataset_classes(root)?;
        let what = format!("dataset {}", root.display());
        return Ok(recorded.agree(&what, classes, "the configuration ([classes] names)")?);
    }
    let mut json = serde_json::to_vec(classes).expect("a vocabulary serialises");
    json.push(b'\n');
    crate::write_atomic(path, &json)?;
    Ok(())
}

fn has_tables(root: &Path) -> bool {
    root.join(crate::layout::table_dir(tessera_schema::Table::Scenes)).exists()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("tessera-store-classes-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn recorded_once_checked_after_and_absent_means_default() {
        let dir = temp_dir("recorded");
        let root = dir.as_path();
        assert_eq!(dataset_classes(root).unwrap(), ClassVocabulary::default());
        let four = ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
        record_dataset_classes(root, &four).unwrap();
        assert_eq!(dataset_classes(root).unwrap(), four);
        record_dataset_classes(root, &four).unwrap();
        let err = record_dataset_classes(root, &ClassVocabulary::default()).unwrap_err().to_string();
        assert!(err.contains("truck") && err.contains("the configuration"), "{err}");
        std::fs::write(root.join(CLASSES_FILE), "[\"a\", \"a\"]").unwrap();
        assert!(matches!(dataset_classes(root), Err(DatasetClassesError::Invalid { .. })));
    }

    #[test]
    fn an_old_dataset_with_tables_has_the_default_three() {
        let dir = temp_dir("old");
        std::fs::create_dir_all(dir.join("scenes")).unwrap();
        let four = ClassVocabulary::new(&["vehicle", "pedestrian", "cyclist", "truck"]).unwrap();
        assert!(matches!(record_dataset_classes(&dir, &four), Err(DatasetClassesError::Mismatch(_))));
        record_dataset_classes(&dir, &ClassVocabulary::default()).unwrap();
        assert!(!dir.join(CLASSES_FILE).exists());
    }
}
