//! The force record as CSV: a header of the record's typed [`columns`]
//! (`t`, then per tool `<name>_fx,<name>_fy,<name>_fz,<name>_pen`, the contact point
//! `_cx,_cy,_cz` of distance and volume tools, the torque `_tx,_ty,_tz` of volume tools,
//! then per constraint `_fx,_fy,_fz`), then one row per sample. Forces in N, torques in
//! N*m, time in s, positions in m, `_pen` in m (depth) or m^3 (overlap volume); an empty
//! field where a contact point is absent.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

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

/// A CSV file being written row by row; rows already written survive a later error.
pub struct ForceCsv {
    path: PathBuf,
    writer: csv::Writer<BufWriter<File>>,
}

impl ForceCsv {
    /// Creates the file and writes the header of `cols`.
    pub fn create(path: &Path, cols: &[Column]) -> Result<ForceCsv> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut writer = csv::Writer::from_writer(BufWriter::new(file));
        writer
            .write_record(columns::names(cols))
            .map_err(|e| csv_err(path, e))?;
        Ok(ForceCsv {
            path: path.to_path_buf(),
            writer,
        })
    }

    /// Appends one row (a sample's values in the header's columns).
    pub fn write_row(&mut self, r: &[f64]) -> Result<()> {
        self.writer
            .write_record(r.iter().map(|v| {
                if v.is_nan() {
                    String::new()
                } else {
                    format!("{:e}", v + 0.0)
                }
            }))
            .map_err(|e| csv_err(&self.path, e))
    }

    /// Flushes everything written so far to disk.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush().map_err(|e| Error::io(&self.path, e))
    }
}

impl crate::run::RunObserver for ForceCsv {
    fn sample(&mut self, _sample: &Sample, row: &[f64]) -> Result<()> {
        self.write_row(row)
    }

    fn end(&mut self) {
        let _ = self.writer.flush();
    }
}

impl Drop for ForceCsv {
    fn drop(&mut self) {
        let _ = self.writer.flush();
    }
}

fn csv_err(path: &Path, e: csv::Error) -> Error {
    Error::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}
