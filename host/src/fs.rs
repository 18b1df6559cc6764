//! Files in and out. Every file plume writes (policies, checkpoints, reports, plots, saved
//! states) goes through [`write_atomic`] or its two variants, so a crash or a full disk
//! leaves the old file or the new, never half of one. Every file it reads whole goes through
//! [`read_bounded`], so that `/dev/zero` or a runaway file is an error, not an exhausted
//! memory; [`check_output`] lets a long run refuse an output it could not write before it
//! starts rather than after.

use std::io::Write as _;
use std::path::{Path, PathBuf};

/// Why a file could not be written; the file at the path is as it was.
#[derive(Debug, thiserror::Error)]
#[error("writing {}", path.display())]
pub struct WriteError {
    /// The file that was to be written.
    pub path: PathBuf,
    /// What failed.
    #[source]
    pub source: std::io::Error,
}

/// The largest file [`read_bounded`] reads (the largest policy plume makes, 670 alpha vectors of
/// the windy cases, is 35 MB; a DQN checkpoint with its replay memory about 60 MB).
pub const MAX_INPUT_BYTES: u64 = 512 << 20;

/// Why a file could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReadError {
    /// Opening or reading failed.
    #[error("reading {}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        #[source]
        source: std::io::Error,
    },
    /// The file is larger than plume reads.
    #[error("{} is larger than {limit} bytes: not a file plume reads", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// The limit.
        limit: u64,
    },
}

/// The whole file at `path`, if it is at most [`MAX_INPUT_BYTES`] long (a device or a pipe is
/// read up to that and refused past it).
pub fn read_bounded(path: &Path) -> Result<Vec<u8>, ReadError> {
    use std::io::Read as _;
    let io = |source| ReadError::Io {
        path: path.to_owned(),
        source,
    };
    let too_large = || ReadError::TooLarge {
        path: path.to_owned(),
        limit: MAX_INPUT_BYTES,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if meta.is_file() && meta.len() > MAX_INPUT_BYTES {
        return Err(too_large());
    }
    let mut bytes = Vec::new();
    file.take(MAX_INPUT_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_INPUT_BYTES {
        return Err(too_large());
    }
    Ok(bytes)
}

/// Checks, before a long run, that `path` can be written: its directory exists and takes a
/// new file (a probe, removed at once).
pub fn check_output(path: &Path) -> Result<(), WriteError> {
    let stem = path.file_name().unwrap_or_default().to_string_lossy();
    let probe = path.with_file_name(format!(".{stem}.probe"));
    std::fs::File::create(&probe).map_err(|source| WriteError {
        path: path.to_owned(),
        source,
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Writes `bytes` to `path`: into a temporary file beside it, synced to disk, then renamed
/// over it, and the directory synced. On error the temporary file is removed and `path` is
/// untouched.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), WriteError> {
    let mut file = AtomicFile::create(path)?;
    file.write_all(bytes).map_err(|e| file.error(e))?;
    file.commit()
}

/// Writes `path` atomically through `write`, which is given a temporary path beside it to
/// write (named `.STEM.tmp.EXT`, with `path`'s extension, for writers such as image encoders
/// that choose their format by it): the file is then synced and renamed over `path`. On any
/// error the temporary file is removed and `path` is untouched.
pub fn write_atomic_with<E: From<WriteError>>(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), E>,
) -> Result<(), E> {
    let stem = path.file_stem().unwrap_or_default().to_string_lossy();
    let tmp_name = match path.extension() {
        Some(ext) => format!(".{stem}.tmp.{}", ext.to_string_lossy()),
        None => format!(".{stem}.tmp"),
    };
    let tmp = path.with_file_name(tmp_name);
    let fail = |source| WriteError {
        path: path.to_owned(),
        source,
    };
    if let Err(e) = write(&tmp) {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    // Opened for writing: some platforms sync only a writable handle.
    let file = std::fs::OpenOptions::new().write(true).open(&tmp);
    publish(file, &tmp, path).map_err(|e| E::from(fail(e)))
}

/// The end of every atomic write: syncs `file` (written at `tmp`), renames it over `path` and
/// syncs the directory; on error removes `tmp`, so the old file stays and nothing is left.
fn publish(file: std::io::Result<std::fs::File>, tmp: &Path, path: &Path) -> std::io::Result<()> {
    let done = file
        .and_then(|f| f.sync_all())
        .and_then(|()| std::fs::rename(tmp, path));
    if done.is_err() {
        // A full disk leaves a partial temporary file: remove it, keep the old file.
        let _ = std::fs::remove_file(tmp);
        return done;
    }
    sync_dir(path);
    Ok(())
}

/// Syncs `path`'s directory, so that a rename into it survives a crash. Not every platform
/// can sync a directory; the rename is what matters.
fn sync_dir(path: &Path) {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if let Ok(d) = std::fs::File::open(dir) {
        let _ = d.sync_all();
    }
}

/// A file written in pieces (a large export) that appears at its path, whole, only on
/// [`Self::commit`]; dropped without it, it leaves nothing behind and the old file as it was.
#[derive(Debug)]
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<std::io::BufWriter<std::fs::File>>,
}

impl AtomicFile {
    /// Starts writing `path` (into `path` with `.tmp` appended to its name).
    pub fn create(path: &Path) -> Result<AtomicFile, WriteError> {
        let mut tmp_name = path.file_name().unwrap_or_default().to_owned();
        tmp_name.push(".tmp");
        let tmp = path.with_file_name(tmp_name);
        let file = std::fs::File::create(&tmp).map_err(|source| WriteError {
            path: path.to_owned(),
            source,
        })?;
        Ok(AtomicFile {
            path: path.to_owned(),
            tmp,
            file: Some(std::io::BufWriter::new(file)),
        })
    }

    /// The error of a failed write to this file.
    pub fn error(&self, source: std::io::Error) -> WriteError {
        WriteError {
            path: self.path.clone(),
            source,
        }
    }

    /// Syncs the file, renames it over the path and syncs the directory.
    pub fn commit(mut self) -> Result<(), WriteError> {
        let Some(file) = self.file.take() else {
            return Ok(());
        };
        let file = file
            .into_inner()
            .map_err(std::io::IntoInnerError::into_error);
        publish(file, &self.tmp, &self.path).map_err(|e| self.error(e))
    }
}

impl std::io::Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self.file.as_mut() {
            Some(f) => f.write(buf),
            None => Err(std::io::ErrorKind::BrokenPipe.into()),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().map_or(Ok(()), std::io::Write::flush)
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_file_and_leaves_no_temporary() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("state.bin");
        write_atomic(&path, b"first").unwrap();
        write_atomic(&path, b"second").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"second");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["state.bin"]);
        // The temporary name extends the whole file name, so even a file called `*.tmp` is
        // replaced atomically rather than written in place.
        let tmp_named = dir.path().join("b.tmp");
        write_atomic(&tmp_named, b"one").unwrap();
        write_atomic(&tmp_named, b"two").unwrap();
        assert_eq!(std::fs::read(&tmp_named).unwrap(), b"two");
        assert!(!dir.path().join("b.tmp.tmp").exists());
    }

    #[test]
    fn a_failed_write_keeps_the_old_file_and_says_which() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing").join("out.json");
        let e = write_atomic(&path, b"x").unwrap_err();
        assert!(e.to_string().contains("out.json"), "{e}");
        // A directory in the way of the rename: the temporary is cleaned up.
        let blocked = dir.path().join("blocked");
        std::fs::create_dir(&blocked).unwrap();
        std::fs::write(blocked.join("inside"), b"kept").unwrap();
        assert!(write_atomic(&blocked, b"x").is_err());
        assert!(!dir.path().join("blocked.tmp").exists());
        assert_eq!(std::fs::read(blocked.join("inside")).unwrap(), b"kept");
    }

    #[test]
    fn a_writer_given_a_path_writes_atomically_and_fails_cleanly() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.png");
        write_atomic(&path, b"old").unwrap();
        // The writer sees a temporary name with the same extension.
        write_atomic_with(&path, |tmp: &Path| {
            assert_eq!(tmp.extension().unwrap(), "png");
            assert_ne!(tmp, path);
            std::fs::write(tmp, b"new").map_err(|source| WriteError {
                path: tmp.to_owned(),
                source,
            })
        })
        .unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        // A writer that fails half-way leaves the old file and no temporary.
        let failed = write_atomic_with(&path, |tmp: &Path| {
            std::fs::write(tmp, b"half").unwrap();
            Err(WriteError {
                path: tmp.to_owned(),
                source: std::io::ErrorKind::StorageFull.into(),
            })
        });
        assert!(failed.is_err());
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["curve.png"]);
    }

    #[test]
    fn reads_are_bounded_and_outputs_checked_before_a_run() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("policy.plume");
        std::fs::write(&path, b"bytes").unwrap();
        assert_eq!(read_bounded(&path).unwrap(), b"bytes");
        // A device that never ends is refused at the limit, not read until memory runs out.
        if Path::new("/dev/zero").exists() {
            let e = read_bounded(Path::new("/dev/zero")).unwrap_err();
            assert!(matches!(e, ReadError::TooLarge { .. }), "{e}");
        }
        // A file past the limit is refused from its size alone (a sparse file: no disk used).
        let big = dir.path().join("big.plume");
        std::fs::File::create(&big)
            .unwrap()
            .set_len(MAX_INPUT_BYTES + 1)
            .unwrap();
        assert!(matches!(
            read_bounded(&big),
            Err(ReadError::TooLarge { .. })
        ));
        assert!(matches!(
            read_bounded(&dir.path().join("absent")),
            Err(ReadError::Io { .. })
        ));
        assert!(check_output(&dir.path().join("out.png")).is_ok());
        assert!(!dir.path().join(".out.png.probe").exists());
        let e = check_output(&dir.path().join("missing").join("out.png")).unwrap_err();
        assert!(e.to_string().contains("out.png"), "{e}");
    }

    #[test]
    fn a_file_dropped_before_its_commit_leaves_the_old_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.pomdp");
        write_atomic(&path, b"old").unwrap();
        let mut file = AtomicFile::create(&path).unwrap();
        file.write_all(b"half of a new").unwrap();
        drop(file);
        assert_eq!(std::fs::read(&path).unwrap(), b"old");
        assert!(!dir.path().join("model.pomdp.tmp").exists());
        let mut file = AtomicFile::create(&path).unwrap();
        file.write_all(b"new").unwrap();
        file.commit().unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new");
    }
}
