//! Atomic file output: write to a temporary file in the same folder, then rename, so a
//! failed or interrupted run never leaves a half-written file.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::SimError;

/// A file being written: the bytes go to a temporary file next to `path`, which
/// replaces `path` only on [`AtomicFile::commit`]. Dropped without a commit (an error,
/// a panic, a diverging run), the temporary file is removed and `path` is untouched.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Start writing `path` (its folder is created if needed).
    pub fn create(path: &Path) -> Result<AtomicFile, SimError> {
        let dir = path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .unwrap_or(Path::new("."));
        std::fs::create_dir_all(dir).map_err(|e| io_error(path, e))?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
        let file = std::fs::File::create(&tmp).map_err(|e| io_error(path, e))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            file: Some(BufWriter::new(file)),
        })
    }

    /// Append bytes.
    pub fn write_all(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let r = match self.file.as_mut() {
            Some(f) => f.write_all(bytes),
            None => Ok(()),
        };
        r.map_err(|e| io_error(&self.path, e))
    }

    /// The temporary file the bytes go to until the commit (flush first to read them back).
    pub fn staged_path(&self) -> &Path {
        &self.tmp
    }

    /// Flush, sync and move the file into place.
    pub fn commit(mut self) -> Result<(), SimError> {
        let file = self.file.take();
        let result = (|| {
            if let Some(f) = file {
                let f = f.into_inner().map_err(|e| e.into_error())?;
                f.sync_all()?;
            }
            std::fs::rename(&self.tmp, &self.path)
        })();
        result.map_err(|e| io_error(&self.path, e))
    }
}

/// Writes go to the temporary file (what a streaming writer, such as a Parquet writer,
/// needs).
impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self.file.as_mut() {
            Some(f) => f.write(buf),
            None => Err(std::io::Error::other("the file was committed")),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self.file.as_mut() {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        // after a successful commit the temporary file no longer exists
        self.file.take();
        let _ = std::fs::remove_file(&self.tmp);
    }
}

fn io_error(path: &Path, e: std::io::Error) -> SimError {
    SimError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Write `bytes` to `path` atomically.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), SimError> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)?;
    f.commit()
}

/// Round-trip-exact text for a number (`{:?}` of f64: shortest form that parses back to
/// the same bits; exponent notation for very large or small magnitudes).
pub fn fmt_f64(x: f64) -> String {
    format!("{x:?}")
}

/// [`fmt_f64`] appended to `out`, without a temporary string (the CSV writers' path).
pub fn write_f64(out: &mut String, x: f64) {
    use std::fmt::Write;
    // writing into a String cannot fail
    let _ = write!(out, "{x:?}");
}

/// A number as a person writes it: rounded to 10 significant digits, then the shortest
/// text of that (`31.51`, not `31.509999999999998`); exponent form outside
/// `1e-4 ≤ |x| < 1e9`. For inputs, limits and times in reports; data files keep
/// [`fmt_f64`].
pub fn human(x: f64) -> String {
    if !x.is_finite() || x == 0.0 {
        return format!("{x}");
    }
    let rounded: f64 = format!("{x:.9e}").parse().unwrap_or(x);
    if (1e-4..1e9).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}

/// [`human`] of each entry, as `[a, b, c]`.
pub fn human_list(xs: &[f64]) -> String {
    format!(
        "[{}]",
        xs.iter().map(|x| human(*x)).collect::<Vec<_>>().join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_atomically_and_replaces() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a/b.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        let leftovers: Vec<_> = std::fs::read_dir(p.parent().unwrap()).unwrap().collect();
        assert_eq!(leftovers.len(), 1);
    }

    #[test]
    fn an_uncommitted_file_leaves_the_old_one_and_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("out.csv");
        std::fs::write(&p, "old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half a new fi").unwrap();
            // the failure between write and rename: dropped without commit
        }
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "old");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn a_failed_rename_is_an_error_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        // a non-empty folder where the file should go: the rename fails
        let p = dir.path().join("taken");
        std::fs::create_dir(&p).unwrap();
        std::fs::write(p.join("keep"), "kept").unwrap();
        let err = write_atomic(&p, b"new").unwrap_err();
        assert!(err.to_string().contains("taken"), "{err}");
        assert_eq!(std::fs::read_to_string(p.join("keep")).unwrap(), "kept");
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn numbers_are_written_as_a_person_would() {
        assert_eq!(human(30.58 + 0.93), "31.51");
        assert_eq!(human(0.1 + 0.2), "0.3");
        assert_eq!(human(-2.5e-7), "-2.5e-7");
        assert_eq!(human(3.0), "3");
        assert_eq!(human(1.0 / 3.0), "0.3333333333");
        assert_eq!(human(6.02e23), "6.02e23");
        assert_eq!(human_list(&[0.1 + 0.2, 7.0]), "[0.3, 7]");
    }

    #[test]
    fn numbers_round_trip() {
        for x in [0.1, 1e-300, 31.51, -2.5e20, 0.0] {
            assert_eq!(fmt_f64(x).parse::<f64>().unwrap().to_bits(), x.to_bits());
        }
    }
}
