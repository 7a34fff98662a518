//! The force record as CSV: `t`, then per tool `<name>_fx,<name>_fy,<name>_fz,<name>_pen`,
//! then per constraint `<name>_fx,<name>_fy,<name>_fz`. Forces in N, time in s, `_pen` in m.

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::scene::Scene;
use crate::stepper::Sample;

/// Column names for a scene's CSV record, in order.
pub fn header(scene: &Scene) -> Vec<String> {
    let mut h = vec!["t".to_string()];
    for t in &scene.tools {
        for c in ["fx", "fy", "fz", "pen"] {
            h.push(format!("{}_{c}", t.name));
        }
    }
    for c in &scene.constraints {
        for a in ["fx", "fy", "fz"] {
            h.push(format!("{}_{a}", c.name));
        }
    }
    h
}

/// One CSV row's values, in [`header`] order.
pub fn row(sample: &Sample) -> Vec<f64> {
    let mut r = vec![sample.time_s];
    for (f, p) in sample.tool_force_n.iter().zip(&sample.tool_penetration) {
        r.extend_from_slice(f);
        r.push(*p);
    }
    for f in &sample.constraint_force_n {
        r.extend_from_slice(f);
    }
    r
}

/// A CSV file being written row by row; rows already written survive a later error.
pub struct ForceCsv {
    path: PathBuf,
    writer: csv::Writer<BufWriter<File>>,
}

impl ForceCsv {
    /// Creates the file and writes the header.
    pub fn create(path: &Path, scene: &Scene) -> Result<ForceCsv> {
        let file = File::create(path).map_err(|e| Error::io(path, e))?;
        let mut writer = csv::Writer::from_writer(BufWriter::new(file));
        writer
            .write_record(header(scene))
            .map_err(|e| csv_err(path, e))?;
        Ok(ForceCsv {
            path: path.to_path_buf(),
            writer,
        })
    }

    /// Appends one sample.
    pub fn write(&mut self, sample: &Sample) -> Result<()> {
        let r = row(sample);
        self.writer
            .write_record(r.iter().map(|v| format!("{:e}", v + 0.0)))
            .map_err(|e| csv_err(&self.path, e))
    }

    /// Flushes everything written so far to disk.
    pub fn flush(&mut self) -> Result<()> {
        self.writer.flush().map_err(|e| Error::io(&self.path, e))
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
