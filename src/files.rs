//! File inputs, each read with a cap that fits its kind: a file over it (or a device such
//! as `/dev/zero`, which never ends) is refused before it is read into memory, naming the
//! file, its kind and the cap.

use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};

/// Largest scene file, bytes: a scene is a few kilobytes of TOML; a mesh is its own file.
pub const MAX_SCENE_BYTES: u64 = 16 << 20;
/// Largest measured-force or trajectory CSV, bytes: an hour of 1 kHz rows is about 200 MB.
pub const MAX_CSV_BYTES: u64 = 256 << 20;
/// Largest mesh (STL) file, bytes: a 10-million-triangle binary STL is 500 MB.
pub const MAX_MESH_BYTES: u64 = 512 << 20;

/// The bytes of `path`, at most `cap`: a regular file larger than `cap` is refused from
/// its size before anything is read, anything else (a pipe, a device) after `cap` bytes.
/// `kind` names the file in the message ("a trajectory", "a mesh").
pub fn read_capped(path: &Path, cap: u64, kind: &str) -> Result<Vec<u8>> {
    let too_big = || Error::Data {
        path: path.display().to_string(),
        message: format!(
            "more than {} MiB: too large for {kind} (is it the right file?)",
            cap >> 20
        ),
    };
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        return Err(Error::Data {
            path: path.display().to_string(),
            message: format!("is a folder, not {kind}"),
        });
    }
    if meta.is_file() && meta.len() > cap {
        return Err(too_big());
    }
    let mut bytes = Vec::new();
    file.take(cap + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    if bytes.len() as u64 > cap {
        return Err(too_big());
    }
    Ok(bytes)
}

/// [`read_capped`] as UTF-8 text; text that is not UTF-8 is refused with the line and
/// byte where it stops being so.
pub fn read_capped_text(path: &Path, cap: u64, kind: &str) -> Result<String> {
    let bytes = read_capped(path, cap, kind)?;
    String::from_utf8(bytes).map_err(|e| {
        let at = e.utf8_error().valid_up_to();
        let good = &e.as_bytes()[..at];
        let line = good.iter().filter(|&&b| b == b'\n').count() + 1;
        let col = at - good.iter().rposition(|&b| b == b'\n').map_or(0, |p| p + 1) + 1;
        Error::Data {
            path: path.display().to_string(),
            message: format!(
                "not UTF-8 text: invalid byte 0x{:02x} at line {line}, byte {col} of the line \
                 (byte {at} of the file)",
                e.as_bytes()[at]
            ),
        }
    })
}
