//! File plumbing every curbfuse crate shares: the I/O error that names its file ([`AtPath::at`]
//! makes one), and the one atomic write of a result file.
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// An I/O failure on a named file (each crate's error type wraps it as its `Io` variant).
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct IoError {
    /// The file or directory.
    pub path: PathBuf,
    /// The cause.
    pub source: std::io::Error,
}

impl IoError {
    /// The failure `source` on `path`.
    pub fn new(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        IoError {
            path: path.into(),
            source,
        }
    }
}

/// `.at(path)` on an I/O result: its error becomes an [`IoError`] naming `path`, which `?` turns
/// into the caller's own error type (every crate's error has `From<IoError>`).
pub trait AtPath<T> {
    /// The result, its error naming `path`.
    fn at(self, path: impl Into<PathBuf>) -> Result<T, IoError>;
}

impl<T> AtPath<T> for std::io::Result<T> {
    fn at(self, path: impl Into<PathBuf>) -> Result<T, IoError> {
        self.map_err(|e| IoError::new(path, e))
    }
}

/// Write `bytes` to `path` atomically, the one way every crate writes a result file: create the
/// directory, write a temp file beside the target, fsync, rename, fsync the directory. A reader
/// sees the old file or the new one, never half of one; a failed write leaves no temp file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), IoError> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| IoError::new(dir, e))?;
    let tmp = tmp_path(path);
    let res = (|| -> std::io::Result<()> {
        let mut f = File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        drop(f);
        std::fs::rename(&tmp, path)?;
        // Persist the rename itself.
        if let Ok(d) = File::open(dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if let Err(e) = res {
        let _ = std::fs::remove_file(&tmp);
        return Err(IoError::new(path, e));
    }
    Ok(())
}

/// The temp file of `path` (hidden, beside it, unique to this process) that [`write_atomic`] and
/// the streaming writers rename into place.
pub fn tmp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_names_the_file_in_the_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("missing.csv");
        let e = std::fs::read(&p).at(&p).unwrap_err();
        assert_eq!(e.path, p);
        assert_eq!(e.source.kind(), std::io::ErrorKind::NotFound);
        assert!(
            e.to_string().starts_with(&format!("{}: ", p.display())),
            "{e}"
        );
        assert_eq!(
            std::fs::read(dir.path()).at(dir.path()).unwrap_err().path,
            dir.path()
        );
    }

    #[test]
    fn writes_replace_whole_files_and_leave_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("a.txt");
        write_atomic(&p, b"first version, longer").unwrap();
        write_atomic(&p, b"second").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(p.parent().unwrap())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["a.txt"]);
    }

    #[test]
    fn a_failed_write_names_the_file_and_leaves_nothing() {
        let dir = tempfile::tempdir().unwrap();
        // The target is an existing directory: the rename fails.
        let p = dir.path().join("taken");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("x"), b"x").unwrap();
        let e = write_atomic(&p, b"data").unwrap_err();
        assert_eq!(e.path, p);
        assert!(e.to_string().starts_with(&p.display().to_string()));
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["taken"]);
    }
}
