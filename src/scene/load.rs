//! The scene loader: text or file -> a validated [`Scene`] whose relative paths are
//! resolved (against the scene file's folder) *before* anything uses them, and whose
//! `substeps = "auto"` is resolved last, from the model the scene builds.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use super::{Scene, ShapeSpec};
use crate::contact::mesh::TriMesh;
use crate::error::{Error, Result};

/// Reads, parses and validates the scene file at `path`: relative tool mesh paths are
/// made absolute against the file's folder, then `substeps = "auto"` is resolved.
pub fn load(path: &Path) -> Result<Scene> {
    let text = read_capped(path)?;
    let dir = path
        .parent()
        .map(|p| {
            if p.as_os_str().is_empty() {
                Path::new(".")
            } else {
                p
            }
        })
        .map(Path::to_path_buf);
    from_text(&text, &path.display().to_string(), dir)
}

/// Largest scene file read, bytes (see [`crate::files`]).
pub const MAX_SCENE_BYTES: u64 = crate::files::MAX_SCENE_BYTES;

/// The text of `path`, refusing a file (or a device such as `/dev/zero`) of more than
/// [`MAX_SCENE_BYTES`] before reading it into memory, and text that is not UTF-8 with the
/// line and byte where it stops being so.
fn read_capped(path: &Path) -> Result<String> {
    crate::files::read_capped_text(
        path,
        MAX_SCENE_BYTES,
        "a scene file (a few kilobytes of TOML)",
    )
    .map_err(|e| match e {
        Error::Data { path, message } => Error::SceneParse {
            source_name: path,
            message,
        },
        e => e,
    })
}

/// Parses and validates `text` (named `source_name` in errors); relative paths are taken
/// from `base_dir` (the working directory when `None`).
pub fn from_text(text: &str, source_name: &str, base_dir: Option<PathBuf>) -> Result<Scene> {
    let parse_error = |e: toml::de::Error| Error::SceneParse {
        source_name: source_name.to_string(),
        message: crate::error::escape_controls(e.to_string().trim_end()),
    };
    let raw: toml::Value = toml::from_str(text).map_err(parse_error)?;
    section_kinds(&raw)?;
    let mut scene: Scene = toml::from_str(text).map_err(parse_error)?;
    // Fixed-size arrays take their first values and ignore the rest: compare each array of
    // the text with the scene's own, and refuse one that is longer.
    if let Ok(ours) = toml::Value::try_from(&scene) {
        longer_arrays(&raw, &ours, "")?;
    }
    scene.base_dir = base_dir;
    resolve_paths(&mut scene);
    scene.validate()?;
    Ok(scene)
}

/// Refuses a section written as the wrong kind of table: `[[object]]` (a list) where a
/// scene has one `[object]`, or `[tool]` (one table) where tools are `[[tool]]`.
fn section_kinds(raw: &toml::Value) -> Result<()> {
    let Some(t) = raw.as_table() else {
        return Ok(());
    };
    for key in [
        "object",
        "material",
        "simulation",
        "output",
        "haptic",
        "floor",
    ] {
        if t.get(key).is_some_and(toml::Value::is_array) {
            return Err(Error::invalid(
                key,
                format!("written as [[{key}]] (a list of tables); a scene has one: write [{key}]"),
            ));
        }
    }
    for key in ["tool", "constraint"] {
        if t.get(key).is_some_and(toml::Value::is_table) {
            return Err(Error::invalid(
                key,
                format!("written as [{key}] (one table); write [[{key}]] for each {key}"),
            ));
        }
    }
    Ok(())
}

/// The first array of `raw` (the scene's text) with more values than the same key of
/// `ours` (the parsed scene), as an error naming its key.
fn longer_arrays(raw: &toml::Value, ours: &toml::Value, key: &str) -> Result<()> {
    use toml::Value as V;
    match (raw, ours) {
        (V::Table(a), V::Table(b)) => {
            for (k, v) in a {
                if let Some(w) = b.get(k) {
                    let key = if key.is_empty() {
                        k.clone()
                    } else {
                        format!("{key}.{k}")
                    };
                    longer_arrays(v, w, &key)?;
                }
            }
        }
        (V::Array(a), V::Array(b)) => {
            if a.len() > b.len() {
                return Err(Error::invalid(
                    key,
                    format!(
                        "has {} values; it takes {} (the rest would be ignored)",
                        a.len(),
                        b.len()
                    ),
                ));
            }
            for (i, (v, w)) in a.iter().zip(b).enumerate() {
                longer_arrays(v, w, &format!("{key}[{i}]"))?;
            }
        }
        _ => {}
    }
    Ok(())
}

/// Makes every relative path in `scene` absolute against its `base_dir`.
fn resolve_paths(scene: &mut Scene) {
    let Some(dir) = scene.base_dir.clone() else {
        return;
    };
    let dir = std::path::absolute(&dir).unwrap_or(dir);
    for t in &mut scene.tools {
        if let ShapeSpec::Mesh { path, .. } = &mut t.shape
            && Path::new(path.as_str()).is_relative()
        {
            *path = dir.join(&*path).display().to_string();
        }
    }
}

/// Meshes by path and the bits of their scale.
type Meshes = HashMap<(PathBuf, u64), Arc<TriMesh>>;

/// Tool meshes read so far, by path and scale, shared by a scene's clones.
#[derive(Clone, Default)]
pub struct MeshCache(Arc<Mutex<Meshes>>);

impl MeshCache {
    /// The mesh at `path` scaled by `scale`, read on first use.
    pub fn get(&self, path: &Path, scale: f64) -> Result<Arc<TriMesh>> {
        let key = (path.to_path_buf(), scale.to_bits());
        if let Some(m) = self.0.lock().ok().and_then(|c| c.get(&key).cloned()) {
            return Ok(m);
        }
        let mesh = Arc::new(crate::contact::mesh::load_stl(path, scale)?);
        if let Ok(mut c) = self.0.lock() {
            c.insert(key, mesh.clone());
        }
        Ok(mesh)
    }

    /// Meshes held.
    pub fn len(&self) -> usize {
        self.0.lock().map(|c| c.len()).unwrap_or(0)
    }

    /// Whether none is held.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl std::fmt::Debug for MeshCache {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "MeshCache({} meshes)", self.len())
    }
}

/// A cache is not part of a scene's value: two scenes compare equal whatever they read.
impl PartialEq for MeshCache {
    fn eq(&self, _: &MeshCache) -> bool {
        true
    }
}
