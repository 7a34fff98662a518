//! The force record as CSV: `t`, then per tool `<name>_fx,<name>_fy,<name>_fz,<name>_pen`
//! (and, for distance and volume tools, the contact point or overlap centroid
//! `<name>_cx,<name>_cy,<name>_cz`, empty without contact; for volume tools the torque on
//! the tool about its centre `<name>_tx,<name>_ty,<name>_tz`), then per constraint
//! `<name>_fx,<name>_fy,<name>_fz`. Forces in N, torques in N*m, time in s, positions in
//! m, `_pen` in m (depth) or m^3 (overlap volume of a volume tool).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::error::{Error, Result};
use crate::scene::{PenaltyKind, Scene};
use crate::stepper::Sample;

/// Column names for a scene's CSV record, in order.
pub fn header(scene: &Scene) -> Vec<String> {
    let mut h = vec!["t".to_string()];
    for (t, point) in scene.tools.iter().zip(point_columns(scene)) {
        for c in ["fx", "fy", "fz", "pen"] {
            h.push(format!("{}_{c}", t.name));
        }
        if point {
            for c in ["cx", "cy", "cz"] {
                h.push(format!("{}_{c}", t.name));
            }
        }
        if t.penalty == PenaltyKind::Volume {
            for c in ["tx", "ty", "tz"] {
                h.push(format!("{}_{c}", t.name));
            }
        }
    }
    for c in &scene.constraints {
        for a in ["fx", "fy", "fz"] {
            h.push(format!("{}_{a}", c.name));
        }
    }
    h
}

/// Per scene tool, whether it has contact-point columns (distance and volume tools).
pub fn point_columns(scene: &Scene) -> Vec<bool> {
    scene
        .tools
        .iter()
        .map(|t| t.penalty != PenaltyKind::Nodes)
        .collect()
}

/// One CSV row's values, in [`header`] order (NaN where a contact point is absent).
pub fn row(scene: &Scene, sample: &Sample) -> Vec<f64> {
    let mut r = vec![sample.time_s];
    for (i, point) in point_columns(scene).into_iter().enumerate() {
        r.extend_from_slice(&sample.tool_force_n[i]);
        r.push(sample.tool_penetration[i]);
        if point {
            let c = sample.tool_point_m.get(i).copied().flatten();
            r.extend_from_slice(&c.unwrap_or([f64::NAN; 3]));
        }
        if scene.tools[i].penalty == PenaltyKind::Volume {
            r.extend_from_slice(&sample.tool_torque_n_m.get(i).copied().unwrap_or([0.0; 3]));
        }
    }
    for f in &sample.constraint_force_n {
        r.extend_from_slice(f);
    }
    r
}

/// A CSV file being written row by row; rows already written survive a later error.
pub struct ForceCsv {
    path: PathBuf,
    scene: Scene,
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
            scene: scene.clone(),
            writer,
        })
    }

    /// Appends one sample.
    pub fn write(&mut self, sample: &Sample) -> Result<()> {
        let r = row(&self.scene, sample);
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
