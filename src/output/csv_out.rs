//! The force record as CSV: a header of the record's typed [`columns`]
//! (`t`, then per tool `<name>_fx,<name>_fy,<name>_fz,<name>_pen`, the contact point
//! `_cx,_cy,_cz` of distance and volume tools, the torque `_tx,_ty,_tz` of volume tools,
//! then per constraint `_fx,_fy,_fz`), then one row per sample. Forces in N, torques in
//! N*m, time in s, positions in m, `_pen` in m (depth) or m^3 (overlap volume); an empty
//! field where a contact point is absent.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::atomic::AtomicFile;
use super::columns::{self, Column};
use crate::error::{Error, Result};
use crate::model::Model;
use crate::stepper::Sample;

/// Column names of `model`'s record, in order.
pub fn header(model: &Model) -> Vec<String> {
    columns::names(&columns::columns(model))
}

/// One row of `model`'s record (NaN where a contact point is absent), in [`header`] order.
pub fn row(model: &Model, sample: &Sample) -> Vec<f64> {
    let mut r = Vec::new();
    columns::fill_row(&columns::columns(model), sample, &mut r);
    r
}

/// A CSV file being written row by row, to a temporary beside its path
/// ([`super::atomic`]): [`ForceCsv::finish`] (or dropping it) renames it into place with every
/// row written so far; if a write fails (a full disk) the whole rows that reached the disk
/// are kept at `<path>.partial` and the file that was at the path is left as it was.
pub struct ForceCsv {
    path: PathBuf,
    file: Option<AtomicFile>,
    rows: u64,
    failed: Option<std::io::Error>,
    line: String,
}

impl ForceCsv {
    /// Creates the temporary and writes the header of `cols`.
    pub fn create(path: &Path, cols: &[Column]) -> Result<ForceCsv> {
        let mut file = AtomicFile::create(path)?;
        let mut header = csv::Writer::from_writer(Vec::new());
        header
            .write_record(columns::names(cols))
            .map_err(|e| csv_err(path, e))?;
        let bytes = header.into_inner().map_err(|e| Error::Output {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        file.write_all(&bytes).map_err(|e| Error::io(path, e))?;
        file.mark();
        Ok(ForceCsv {
            path: path.to_path_buf(),
            file: Some(file),
            rows: 0,
            failed: None,
            line: String::new(),
        })
    }

    /// Rows written so far.
    pub fn rows(&self) -> u64 {
        self.rows
    }

    /// Appends one row (a sample's values in the header's columns, NaN as an empty field).
    pub fn write_row(&mut self, r: &[f64]) -> Result<()> {
        use std::fmt::Write as _;
        if let Some(e) = &self.failed {
            return Err(Error::io(
                &self.path,
                std::io::Error::new(e.kind(), e.to_string()),
            ));
        }
        let Some(file) = self.file.as_mut() else {
            return Err(Error::Output {
                path: self.path.display().to_string(),
                message: "written after it was finished".into(),
            });
        };
        self.line.clear();
        for (i, v) in r.iter().enumerate() {
            if i > 0 {
                self.line.push(',');
            }
            if !v.is_nan() {
                let _ = write!(self.line, "{:e}", v + 0.0);
            }
        }
        self.line.push('\n');
        match file.write_all(self.line.as_bytes()) {
            Ok(()) => {
                file.mark();
                self.rows += 1;
                Ok(())
            }
            Err(e) => {
                let err = Error::io(&self.path, std::io::Error::new(e.kind(), e.to_string()));
                self.failed = Some(e);
                Err(err)
            }
        }
    }

    /// Flushes the rows written so far to the temporary (they reach the path at
    /// [`ForceCsv::finish`]).
    pub fn flush(&mut self) -> Result<()> {
        match self.file.as_mut() {
            Some(f) => f.flush().map_err(|e| Error::io(&self.path, e)),
            None => Ok(()),
        }
    }

    /// Renames the file into place with every row written; returns the row count. After a
    /// failed write, keeps the whole rows at `<path>.partial` instead and returns the
    /// error, saying how many rows were kept and where.
    pub fn finish(&mut self) -> Result<u64> {
        let Some(file) = self.file.take() else {
            return Ok(self.rows);
        };
        match self.failed.take() {
            None => {
                file.commit()?;
                Ok(self.rows)
            }
            Some(e) => {
                let kept = match file.keep_partial() {
                    Some(p) => format!(
                        "the {} whole rows that reached the disk are kept in {}",
                        count_rows(&p),
                        p.display()
                    ),
                    None => "no whole row reached the disk".into(),
                };
                Err(Error::Output {
                    path: self.path.display().to_string(),
                    message: format!("{e}; {kept}; {} was left as it was", self.path.display()),
                })
            }
        }
    }
}

/// Data rows of a kept CSV (its lines less the header).
fn count_rows(p: &Path) -> u64 {
    use std::io::Read;
    let Ok(mut f) = std::fs::File::open(p) else {
        return 0;
    };
    let (mut n, mut buf) = (0u64, vec![0u8; 1 << 16]);
    while let Ok(k) = f.read(&mut buf) {
        if k == 0 {
            break;
        }
        n += buf[..k].iter().filter(|&&b| b == b'\n').count() as u64;
    }
    n.saturating_sub(1)
}

impl crate::run::RunObserver for ForceCsv {
    fn sample(&mut self, _sample: &Sample, row: &[f64]) -> Result<()> {
        self.write_row(row)
    }

    fn end(&mut self) {
        let _ = self.flush();
    }
}

impl Drop for ForceCsv {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

fn csv_err(path: &Path, e: csv::Error) -> Error {
    Error::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}
