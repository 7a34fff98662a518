//! Outputs that a reader never sees half-written and a failed write never destroys.
//!
//! Every file rheotouch writes (CSV, SVG, VTK, PNG, JSON, TOML, Markdown) goes to a
//! temporary file beside its destination (`.<name>.<pid>.<n>.tmp`, same folder, so the
//! rename cannot cross file systems) and is renamed into place only when complete:
//! - a reader of the destination sees the old file or the new one, never a mix;
//! - a write that fails (a full disk, a file-size limit) leaves the old file as it was and
//!   removes the temporary;
//! - of two commands writing the same path at once, each writes its own temporary and the
//!   one that finishes last is what the path holds, whole.
//!
//! A streamed file ([`AtomicFile`], the force CSV) marks each whole record with
//! [`AtomicFile::mark`]. If writing it fails, [`AtomicFile::keep_partial`] cuts the
//! temporary back to the last whole record and renames it to `<name>.partial` (the old file
//! is kept); a run that stops for any other reason (a signal, a divergence) commits the
//! rows written so far into place.

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{Error, Result};

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// The temporary path beside `path` that a write of it goes to.
fn temp_beside(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "output".into());
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    path.with_file_name(format!(".{name}.{}.{n}.tmp", std::process::id()))
}

/// The path that a failed streamed write's whole records are kept at: `<path>.partial`.
pub fn partial_path(path: &Path) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(".partial");
    PathBuf::from(s)
}

/// Writes `bytes` to `path` through a temporary beside it, renamed into place when whole;
/// on any failure the temporary is removed and `path` is as it was.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| Error::io(path, e))?;
    f.commit()
}

/// Checks, before any work, that an output can be created beside `path` (the folder is
/// writable): creates and removes the temporary a write would use.
pub fn probe(path: &Path) -> std::io::Result<()> {
    let tmp = temp_beside(path);
    File::create(&tmp)?;
    std::fs::remove_file(&tmp)
}

/// A file being written to a temporary beside its destination; [`AtomicFile::commit`]
/// renames it into place. Dropped without a commit, the temporary is removed.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
    /// Bytes handed to the writer so far.
    written: u64,
    /// Bytes up to the end of the last whole record ([`AtomicFile::mark`]).
    whole: u64,
}

impl AtomicFile {
    /// Opens the temporary for `path` (the folder must exist and be writable).
    pub fn create(path: &Path) -> Result<AtomicFile> {
        let tmp = temp_beside(path);
        // Readable too: after a failed write, the last whole record is found on disk.
        let file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(true)
            .open(&tmp)
            .map_err(|e| Error::io(path, e))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            out: Some(BufWriter::with_capacity(1 << 16, file)),
            written: 0,
            whole: 0,
        })
    }

    /// The destination.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Records that everything written so far ends a whole record (a CSV row).
    pub fn mark(&mut self) {
        self.whole = self.written;
    }

    /// Flushes, syncs and renames the temporary into place.
    pub fn commit(mut self) -> Result<()> {
        let out = self.out.take().expect("an AtomicFile is committed once");
        let done = out
            .into_inner()
            .map_err(|e| e.into_error())
            .and_then(|f| f.sync_data())
            .and_then(|_| std::fs::rename(&self.tmp, &self.path));
        if let Err(e) = done {
            let _ = std::fs::remove_file(&self.tmp);
            return Err(Error::io(&self.path, e));
        }
        Ok(())
    }

    /// After a failed write: cuts the temporary back to the last whole record and renames
    /// it to [`partial_path`] (the destination is left as it was). Returns that path, or
    /// `None` when no whole record reached the disk (the temporary is then removed).
    pub fn keep_partial(mut self) -> Option<PathBuf> {
        let out = self.out.take()?;
        // Whatever the buffer still holds may not fit: drop it and look at the disk.
        let (file, _) = out.into_parts();
        let kept = last_newline_at_or_before(&file, self.whole)
            .filter(|&end| end > 0)
            .and_then(|end| file.set_len(end).ok())
            .and_then(|_| {
                let p = partial_path(&self.path);
                std::fs::rename(&self.tmp, &p).ok().map(|_| p)
            });
        if kept.is_none() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        kept
    }
}

/// The end (one past the newline) of the last line that lies whole within the first
/// `limit` bytes of `file` and on its disk.
fn last_newline_at_or_before(mut file: &File, limit: u64) -> Option<u64> {
    let end = file.metadata().ok()?.len().min(limit);
    let mut pos = end;
    let mut buf = vec![0u8; 1 << 16];
    while pos > 0 {
        let n = (buf.len() as u64).min(pos);
        pos -= n;
        file.seek(SeekFrom::Start(pos)).ok()?;
        file.read_exact(&mut buf[..n as usize]).ok()?;
        if let Some(i) = buf[..n as usize].iter().rposition(|&b| b == b'\n') {
            return Some(pos + i as u64 + 1);
        }
    }
    Some(0)
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let out = self
            .out
            .as_mut()
            .ok_or_else(|| std::io::Error::other("written after its commit"))?;
        let n = out.write(buf)?;
        self.written += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self.out.as_mut() {
            Some(o) => o.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d =
            std::env::temp_dir().join(format!("rheotouch-atomic-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn a_write_replaces_the_file_whole_and_leaves_no_temporary() {
        let d = dir("write");
        let p = d.join("a.txt");
        write(&p, b"old\n").unwrap();
        write(&p, b"new\n").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new\n");
        assert_eq!(names(&d), ["a.txt"]);
    }

    #[test]
    fn an_uncommitted_file_leaves_the_old_one_and_no_temporary() {
        let d = dir("drop");
        let p = d.join("a.csv");
        write(&p, b"old\n").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half a ro").unwrap();
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old\n");
        assert_eq!(names(&d), ["a.csv"]);
    }

    #[test]
    fn a_partial_stream_keeps_whole_records_beside_the_old_file() {
        let d = dir("partial");
        let p = d.join("a.csv");
        write(&p, b"old\n").unwrap();
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"t,f\n1,2\n").unwrap();
        f.mark();
        f.write_all(b"3,4\n5,").unwrap();
        f.flush().unwrap();
        let kept = f.keep_partial().unwrap();
        assert_eq!(kept, d.join("a.csv.partial"));
        // The last mark was after "1,2\n": "3,4\n" reached the disk but was not marked.
        assert_eq!(std::fs::read(&kept).unwrap(), b"t,f\n1,2\n");
        assert_eq!(std::fs::read(&p).unwrap(), b"old\n");
        assert_eq!(names(&d), ["a.csv", "a.csv.partial"]);
    }

    #[test]
    fn records_that_never_reached_the_disk_are_not_kept() {
        let d = dir("unflushed");
        let p = d.join("a.csv");
        let mut f = AtomicFile::create(&p).unwrap();
        f.write_all(b"t,f\n1,2\n").unwrap();
        f.mark();
        // Nothing flushed: the buffer is dropped, the disk holds no whole line.
        assert_eq!(f.keep_partial(), None);
        assert!(names(&d).is_empty());
    }
}
