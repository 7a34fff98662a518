//! Scene files: the TOML schema (serde), its validation and the embedded default scene.
//!
//! The key names and meanings documented in docs/scene-format.md are a stable contract with users'
//! files: keys may be added, never renamed. Unknown keys are an error that names the key
//! and its line.

mod build;
pub mod load;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
pub use crate::model::{IntegratorKind, MassDistribution, Neighbourhood};

/// The embedded default scene (the paper's compression experiment), with comments.
pub const DEFAULT_SCENE_TOML: &str = include_str!("../../scenes/default.toml");

/// Default memory budget for a lattice's simulation state, bytes (4 GiB).
pub const DEFAULT_MEMORY_BUDGET_BYTES: f64 = 4.0 * 1024.0 * 1024.0 * 1024.0;

/// A whole scene, as read from TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The deformable box object.
    pub object: ObjectSpec,
    /// Its three-element link material.
    pub material: MaterialSpec,
    /// Constraints on node sets (`[[constraint]]` tables).
    #[serde(default, rename = "constraint", skip_serializing_if = "Vec::is_empty")]
    pub constraints: Vec<ConstraintSpec>,
    /// Kinematic rigid tools (`[[tool]]` tables).
    #[serde(default, rename = "tool", skip_serializing_if = "Vec::is_empty")]
    pub tools: Vec<ToolSpec>,
    /// An optional rigid floor.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floor: Option<FloorSpec>,
    /// Time stepping.
    pub simulation: SimulationSpec,
    /// Output sampling.
    #[serde(default)]
    pub output: OutputSpec,
    /// How a haptic device drives a tool (`rheotouch haptic`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub haptic: Option<HapticSpec>,
    /// The folder relative file paths in the scene (tool meshes) are taken from: the scene
    /// file's folder, or the working directory for a scene given as text.
    #[serde(skip)]
    pub base_dir: Option<std::path::PathBuf>,
    /// Tool meshes already read (shared by clones), so that building the model twice
    /// (once for `substeps = "auto"`, once to run) reads each file once.
    #[serde(skip)]
    pub meshes: load::MeshCache,
}

/// `[object]`: a box from the origin to `size`, split into `divisions` intervals.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    /// Edge lengths along x, y, z, m. Ignored along an axis with 0 divisions.
    pub size: [f64; 3],
    /// Intervals per axis; 0 makes the lattice flat (2D) or a line (1D) along that axis.
    pub divisions: [u64; 3],
    /// Total mass of the object, kg.
    pub mass: f64,
    /// Which adjacent points are linked.
    #[serde(default)]
    pub neighbours: Neighbourhood,
    /// How the mass is shared over the points.
    #[serde(default)]
    pub mass_distribution: MassDistribution,
}

/// `[material]`: either per-link `k`, `c1`, `c2`, or moduli `young`, `eta1`, `eta2`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Voigt spring per link, N/m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k: Option<f64>,
    /// Voigt (parallel) damper per link, N*s/m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c1: Option<f64>,
    /// Series damper per link, N*s/m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2: Option<f64>,
    /// Young's modulus of the Voigt spring, Pa (resolution-independent form of `k`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub young: Option<f64>,
    /// Viscosity of the Voigt damper, Pa*s (resolution-independent form of `c1`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta1: Option<f64>,
    /// Viscosity of the series damper, Pa*s (resolution-independent form of `c2`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub eta2: Option<f64>,
}

/// A set of lattice nodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a face (\"-x\", \"+x\", \"-y\", \"+y\", \"-z\", \"+z\"), \"all\", or a list of node indices"
)]
pub enum NodeSelector {
    /// `"-x"` ... `"+z"` (the nodes on that face of the box) or `"all"`.
    Named(String),
    /// Explicit node indices, `i = ix + (nx+1) * (iy + (ny+1) * iz)`.
    Indices(Vec<u64>),
}

/// What a constraint does to its nodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ConstraintKind {
    /// Nodes held at their rest positions.
    Fixed,
    /// Nodes displaced from rest along the keyframed displacement.
    Moving,
}

/// `[[constraint]]`: a kinematic condition on a node set; its reaction force is reported.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstraintSpec {
    /// Unique name; CSV columns are `<name>_fx` etc.
    pub name: String,
    /// Which nodes.
    pub nodes: NodeSelector,
    /// Fixed or moving.
    pub kind: ConstraintKind,
    /// For `moving`: `[t s, dx m, dy m, dz m]` displacement from rest, piecewise linear.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keyframes: Option<Vec<[f64; 4]>>,
}

/// A tool's rigid shape. The keyframed position is the shape's centre (for `point`, the
/// point; for `mesh`, the centre of its bounding box).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum ShapeSpec {
    /// An infinite flat plate through the keyframed point. `normal` points from the plate
    /// into the object: the direction in which the plate pushes. Penalty `nodes`.
    Plate {
        /// Plate normal (any length but zero; normalised on load).
        normal: [f64; 3],
    },
    /// A point: the distance penalty's contact point. Penalty `distance`.
    Point,
    /// A box (the paper's square prism), edges `size` (m) along its local axes. Penalty
    /// `volume`.
    Box {
        /// Edge lengths, m.
        size: [f64; 3],
    },
    /// A ball. Penalty `volume`.
    Sphere {
        /// Radius, m.
        radius: f64,
    },
    /// A capsule along its local z axis: a cylinder of `length` (m, between the two
    /// hemispheres' centres) capped by hemispheres of `radius` (m). Penalty `volume`.
    Capsule {
        /// Radius, m.
        radius: f64,
        /// Distance between the hemispheres' centres, m (0 makes a sphere).
        length: f64,
    },
    /// A closed triangle mesh from an STL file (binary or ASCII), relative paths taken
    /// from the scene file's folder. Penalty `volume`.
    Mesh {
        /// The STL file.
        path: String,
        /// Metres per file unit (STL has none): 1 for metres (default), 0.001 for mm.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        scale: Option<f64>,
    },
}

impl ShapeSpec {
    /// The shape's `kind` as written in scenes.
    pub fn kind(&self) -> &'static str {
        match self {
            ShapeSpec::Plate { .. } => "plate",
            ShapeSpec::Point => "point",
            ShapeSpec::Box { .. } => "box",
            ShapeSpec::Sphere { .. } => "sphere",
            ShapeSpec::Capsule { .. } => "capsule",
            ShapeSpec::Mesh { .. } => "mesh",
        }
    }
}

/// How a tool's contact force is computed (PAPER.md equation 4 in every case).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PenaltyKind {
    /// Node-wise (plates): each surface node past the plate gets `lambda * depth + mu *
    /// speed`; `lambda` N/m and `mu` N*s/m per node.
    Nodes,
    /// The tool is a point: `lambda * depth + mu * speed` below the face it entered
    /// through, spread bilinearly over that face's corners; `lambda` N/m, `mu` N*s/m.
    Distance,
    /// `lambda * V + mu * speed` with `V` the overlap volume by voxels, spread trilinearly
    /// over the overlapped cells' corners; `lambda` N/m^3, `mu` N*s/m.
    Volume,
}

/// `[[tool]]`: a kinematic rigid tool.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolSpec {
    /// Unique name; CSV columns are `<name>_fx`, ..., `<name>_pen`.
    pub name: String,
    /// The tool's shape.
    pub shape: ShapeSpec,
    /// `[t s, x m, y m, z m]` rows: the tool's reference point, piecewise linear.
    pub keyframes: Vec<[f64; 4]>,
    /// Optional `[t s, w, x, y, z]` rows: the orientation quaternion (tool frame to world,
    /// normalised on load), interpolated by slerp. Not for plates (they have a normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub orientation: Option<Vec<[f64; 5]>>,
    /// Penalty method.
    pub penalty: PenaltyKind,
    /// Penalty stiffness: N/m (per node for `nodes`), N/m^3 for `volume`.
    pub lambda: f64,
    /// Penalty damping, N*s/m (per node for `nodes`).
    pub mu: f64,
    /// Voxel edge of the volume penalty, m (required for `volume`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub voxel: Option<f64>,
}

impl ToolSpec {
    /// The unit direction the tool pushes in: a plate's normal, otherwise the direction of
    /// its first keyframed move; `None` for a tool that never moves.
    pub fn push_direction(&self) -> Option<[f64; 3]> {
        let unit = |v: [f64; 3]| {
            let l = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            (l > 0.0).then(|| v.map(|c| c / l))
        };
        if let ShapeSpec::Plate { normal } = self.shape {
            return unit(normal);
        }
        let k0 = self.keyframes.first()?;
        self.keyframes
            .iter()
            .find_map(|k| unit([k[1] - k0[1], k[2] - k0[2], k[3] - k0[3]]))
    }
}

/// `[floor]`: a rigid plane with penalty contact and friction-free sliding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorSpec {
    /// A point on the floor plane, m.
    #[serde(default)]
    pub point: [f64; 3],
    /// Upward normal (towards the object side); default +z.
    #[serde(default = "default_floor_normal")]
    pub normal: [f64; 3],
    /// Penalty stiffness per node, N/m.
    pub lambda: f64,
    /// Penalty damping per node, N*s/m.
    pub mu: f64,
}

fn default_floor_normal() -> [f64; 3] {
    [0.0, 0.0, 1.0]
}

/// Gravity: `false`/`true` (true is `[0, 0, -9.81]`) or an acceleration vector, m/s^2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "false, true (standard gravity along -z) or an acceleration [gx, gy, gz] in m/s^2"
)]
pub enum Gravity {
    /// Off, or standard gravity along -z.
    Switch(bool),
    /// An acceleration vector, m/s^2.
    Vector([f64; 3]),
}

impl Default for Gravity {
    fn default() -> Self {
        Gravity::Switch(false)
    }
}

impl Gravity {
    /// The acceleration, m/s^2, or `None` when off (or exactly zero).
    pub fn acceleration(&self) -> Option<[f64; 3]> {
        match *self {
            Gravity::Switch(false) => None,
            Gravity::Switch(true) => Some([0.0, 0.0, -9.81]),
            Gravity::Vector(g) if g == [0.0; 3] => None,
            Gravity::Vector(g) => Some(g),
        }
    }
}

/// `[simulation]`: time stepping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationSpec {
    /// Integration step, s.
    pub dt: f64,
    /// Each `dt` is split into this many equal substeps (the integrator's step is
    /// `dt / substeps`), or `"auto"`: the fewest that keep the explicit step under 0.9 of
    /// its estimated critical step (resolved when the scene is loaded). Default 1.
    #[serde(default)]
    pub substeps: Substeps,
    /// Whether `substeps` was `"auto"` in the file (it holds the resolved count now).
    #[serde(skip)]
    pub substeps_auto: bool,
    /// Simulated time, s.
    pub duration: f64,
    /// Gravity, off by default.
    #[serde(default)]
    pub gravity: Gravity,
    /// Upper bound on the simulation state's memory, bytes. Default 4 GiB.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub memory_budget: Option<f64>,
    /// Time integrator: `"symplectic"` (explicit, default) or `"implicit"` (backward
    /// Euler, solved by conjugate gradients).
    #[serde(default)]
    pub integrator: IntegratorKind,
    /// Implicit integrator: the conjugate-gradient solve stops when the residual's norm is
    /// under this fraction of the right-hand side's (dimensionless). Default 1e-6.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tolerance: Option<f64>,
    /// Implicit integrator: conjugate-gradient iterations per step at most. Default 100.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_iterations: Option<u32>,
}

/// Default relative tolerance of the implicit integrator's linear solve.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;
/// Default iteration cap of the implicit integrator's linear solve.
pub const DEFAULT_MAX_ITERATIONS: u32 = 100;

/// `simulation.substeps`: a count, or `"auto"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a whole number of substeps (1, 2, ...) or \"auto\""
)]
pub enum Substeps {
    /// This many substeps per `dt`.
    Count(u64),
    /// Chosen from the critical step when the scene is loaded.
    Auto(AutoWord),
}

/// The word `auto`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum AutoWord {
    /// `"auto"`.
    Auto,
}

impl Default for Substeps {
    fn default() -> Self {
        Substeps::Count(1)
    }
}

impl Substeps {
    /// The count (`"auto"` is resolved on load; 1 if it was not).
    pub fn count(&self) -> u64 {
        match *self {
            Substeps::Count(n) => n,
            Substeps::Auto(_) => 1,
        }
    }
}

/// Most substeps `"auto"` may choose per `dt`.
pub const MAX_AUTO_SUBSTEPS: u64 = 100_000;

/// `[haptic]`: the device-to-scene mapping and the servo loop's settings. Every key is
/// optional. Scene position = `offset + scale * rotation * device position`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct HapticSpec {
    /// The tool the device drives (default: the first distance or volume tool, else the
    /// first tool).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool: Option<String>,
    /// Scene metres per device metre (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// Scene position of the device's origin, m (default: the tool's first keyframe).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<[f64; 3]>,
    /// Rotation from device to scene axes, quaternion `[w, x, y, z]` (default identity).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation: Option<[f64; 4]>,
    /// Device newtons per scene newton (default 1; real dough forces exceed a desk
    /// device's few newtons).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_scale: Option<f64>,
    /// Servo rate, Hz (default 1000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// Largest force sent, N (default and upper bound: the device's peak force).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_force: Option<f64>,
    /// Largest rate of change of the force sent, N/s (default 1000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_force_rate: Option<f64>,
    /// Time over which the force is ramped in at the start, s (default 0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp_in: Option<f64>,
    /// The physics may fall this far behind the servo loop before it faults, s
    /// (default 0.1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_lag: Option<f64>,
}

/// `[output]`: sampling of the force record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Time between output samples, s; a whole number of `dt`. Default: every `dt`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every: Option<f64>,
}

impl Scene {
    /// Parses and validates a scene given as text (relative paths in it are taken from the
    /// working directory). `source_name` (a path or `<default>`) goes into error messages.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Scene> {
        load::from_text(text, source_name, None)
    }

    /// Replaces `substeps = "auto"` by the fewest substeps that keep the explicit step under
    /// 0.9 of the critical step estimated from the lattice (`model::stability`). The
    /// loader ([`load`]) calls it once the scene's paths are resolved.
    pub fn resolve_substeps(&mut self) -> Result<()> {
        if !matches!(self.simulation.substeps, Substeps::Auto(_)) {
            return Ok(());
        }
        self.simulation.substeps = Substeps::Count(1);
        let crit = crate::model::stability::critical_step_s(&crate::Model::from_scene(self)?);
        let n = (self.simulation.dt / (0.9 * crit)).ceil().max(1.0);
        if n.is_nan() || n > MAX_AUTO_SUBSTEPS as f64 {
            return Err(Error::invalid(
                "simulation.substeps",
                format!(
                    "\"auto\" would need {n:.0} substeps per dt = {} s (critical step {crit:.3e} s), \
                     over {MAX_AUTO_SUBSTEPS}: use a smaller dt, fewer divisions, heavier points \
                     or softer links",
                    self.simulation.dt
                ),
            ));
        }
        self.simulation.substeps = Substeps::Count(n as u64);
        self.simulation.substeps_auto = true;
        Ok(())
    }

    /// Reads, parses and validates a scene file (see [`load::load`]).
    pub fn from_path(path: &std::path::Path) -> Result<Scene> {
        load::load(path)
    }

    /// The embedded default scene.
    pub fn default_scene() -> Scene {
        Scene::from_toml_str(DEFAULT_SCENE_TOML, "<default>")
            .expect("the embedded default scene is valid (checked by tests)")
    }

    /// A path from the scene, resolved against [`Scene::base_dir`].
    pub fn resolve_path(&self, p: &str) -> std::path::PathBuf {
        let path = std::path::Path::new(p);
        match &self.base_dir {
            Some(d) if path.is_relative() => d.join(path),
            _ => path.to_path_buf(),
        }
    }

    /// Serialises the scene back to TOML (comments are not kept).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scene always serialises")
    }

    /// Number of points along each axis (`divisions + 1`).
    pub fn points_per_axis(&self) -> [u64; 3] {
        self.object.divisions.map(|d| d.saturating_add(1))
    }

    /// Number of mass points, saturating (validation refuses absurd sizes).
    pub fn node_count(&self) -> u64 {
        let p = self.points_per_axis();
        p[0].saturating_mul(p[1]).saturating_mul(p[2])
    }

    /// Output sample interval, s.
    pub fn sample_interval_s(&self) -> f64 {
        self.output.every.unwrap_or(self.simulation.dt)
    }

    /// Integration steps per output sample (validated to be a whole number >= 1).
    pub fn steps_per_sample(&self) -> u64 {
        let ratio = self.sample_interval_s() / self.simulation.dt;
        (ratio.round() as u64).max(1) * self.simulation.substeps.count()
    }

    /// The integrator's step, s: `dt / substeps`.
    pub fn step_s(&self) -> f64 {
        self.simulation.dt / self.simulation.substeps.count() as f64
    }

    /// Number of output samples after t = 0 (the record has this many rows plus one).
    pub fn sample_count(&self) -> u64 {
        (self.simulation.duration / self.sample_interval_s() - 1e-9).ceil() as u64
    }

    /// Memory budget, bytes.
    pub fn memory_budget_bytes(&self) -> f64 {
        self.simulation
            .memory_budget
            .unwrap_or(DEFAULT_MEMORY_BUDGET_BYTES)
    }

    /// Checks every value, returning the first problem found with the key that has it.
    pub fn validate(&self) -> Result<()> {
        let o = &self.object;
        for a in 0..3 {
            let axis = ["x", "y", "z"][a];
            finite(&format!("object.size ({axis})"), o.size[a])?;
            if o.divisions[a] > 0 && o.size[a] <= 0.0 {
                return Err(Error::invalid(
                    "object.size",
                    format!(
                        "the {axis} edge is {} m but must be positive (it has {} divisions)",
                        o.size[a], o.divisions[a]
                    ),
                ));
            }
            if o.divisions[a] > u32::MAX as u64 {
                return Err(Error::invalid(
                    "object.divisions",
                    format!(
                        "{} intervals along {axis} is beyond any lattice this program can hold",
                        o.divisions[a]
                    ),
                ));
            }
        }
        positive("object.mass", o.mass, "kg")?;

        self.validate_material()?;

        let mut names: Vec<&str> = Vec::new();
        let nodes = self.node_count();
        for (i, c) in self.constraints.iter().enumerate() {
            let field = format!("constraint[{i}] ({})", c.name);
            unique_name(&mut names, &c.name, &field)?;
            validate_selector(&c.nodes, nodes, &format!("{field}.nodes"))?;
            match (c.kind, &c.keyframes) {
                (ConstraintKind::Moving, None) => {
                    return Err(Error::invalid(
                        format!("{field}.keyframes"),
                        "a moving constraint needs keyframes [[t, dx, dy, dz], ...]",
                    ));
                }
                (ConstraintKind::Fixed, Some(_)) => {
                    return Err(Error::invalid(
                        format!("{field}.keyframes"),
                        "a fixed constraint takes no keyframes (use kind = \"moving\")",
                    ));
                }
                (_, Some(k)) => keyframes(&format!("{field}.keyframes"), k)?,
                (ConstraintKind::Fixed, None) => {}
            }
        }
        for (i, t) in self.tools.iter().enumerate() {
            let field = format!("tool[{i}] ({})", t.name);
            unique_name(&mut names, &t.name, &field)?;
            keyframes(&format!("{field}.keyframes"), &t.keyframes)?;
            self.validate_tool_shape(&field, t)?;
            let lambda_unit = if t.penalty == PenaltyKind::Volume {
                "N/m^3"
            } else {
                "N/m"
            };
            non_negative(&format!("{field}.lambda"), t.lambda, lambda_unit)?;
            non_negative(&format!("{field}.mu"), t.mu, "N*s/m")?;
        }
        if let Some(f) = &self.floor {
            for (a, v) in f.point.iter().enumerate() {
                finite(&format!("floor.point[{a}]"), *v)?;
            }
            unit_normal("floor.normal", f.normal)?;
            non_negative("floor.lambda", f.lambda, "N/m")?;
            non_negative("floor.mu", f.mu, "N*s/m")?;
        }

        if let Some(h) = &self.haptic {
            self.validate_haptic(h)?;
        }
        let s = &self.simulation;
        positive("simulation.dt", s.dt, "s")?;
        positive("simulation.duration", s.duration, "s")?;
        if s.substeps == Substeps::Count(0) {
            return Err(Error::invalid("simulation.substeps", "must be at least 1"));
        }
        if let Gravity::Vector(g) = s.gravity {
            for (a, v) in g.iter().enumerate() {
                finite(&format!("simulation.gravity[{a}]"), *v)?;
            }
        }
        if let Some(b) = s.memory_budget {
            positive("simulation.memory_budget", b, "bytes")?;
        }
        if let Some(t) = s.tolerance {
            positive("simulation.tolerance", t, "(relative)")?;
            if t >= 1.0 {
                return Err(Error::invalid(
                    "simulation.tolerance",
                    format!("{t} is a relative residual and must be below 1 (try 1e-6)"),
                ));
            }
        }
        if s.max_iterations == Some(0) {
            return Err(Error::invalid(
                "simulation.max_iterations",
                "must be at least 1",
            ));
        }
        if let Some(e) = self.output.every {
            positive("output.every", e, "s")?;
            let ratio = e / s.dt;
            if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 * ratio.max(1.0) {
                return Err(Error::invalid(
                    "output.every",
                    format!(
                        "{e} s is not a whole number of dt = {} s (ratio {ratio:.6})",
                        s.dt
                    ),
                ));
            }
        }
        Ok(())
    }

    fn validate_haptic(&self, h: &HapticSpec) -> Result<()> {
        if let Some(name) = &h.tool
            && !self.tools.iter().any(|t| &t.name == name)
        {
            return Err(Error::invalid(
                "haptic.tool",
                format!("{name:?} is not a tool of this scene"),
            ));
        }
        if h.tool.is_none() && self.tools.is_empty() {
            return Err(Error::invalid(
                "haptic",
                "the scene has no tool for the device to drive",
            ));
        }
        for (key, v, unit) in [
            ("scale", h.scale, "m/m"),
            ("force_scale", h.force_scale, "N/N"),
            ("rate", h.rate, "Hz"),
            ("max_force", h.max_force, "N"),
            ("max_force_rate", h.max_force_rate, "N/s"),
            ("ramp_in", h.ramp_in.map(|r| r.max(1e-300)), "s"),
            ("max_lag", h.max_lag, "s"),
        ] {
            if let Some(v) = v {
                positive(&format!("haptic.{key}"), v, unit)?;
            }
        }
        if let Some(o) = h.offset {
            for (a, v) in o.iter().enumerate() {
                finite(&format!("haptic.offset[{a}]"), *v)?;
            }
        }
        if let Some(q) = h.rotation {
            for v in q {
                finite("haptic.rotation", v)?;
            }
            if q.iter().map(|c| c * c).sum::<f64>() < 1e-24 {
                return Err(Error::invalid(
                    "haptic.rotation",
                    "the quaternion [w, x, y, z] has zero length",
                ));
            }
        }
        if let Some(r) = h.rate
            && !(10.0..=10000.0).contains(&r)
        {
            return Err(Error::invalid(
                "haptic.rate",
                format!("{r} Hz is outside 10 to 10000 Hz"),
            ));
        }
        Ok(())
    }

    fn validate_tool_shape(&self, field: &str, t: &ToolSpec) -> Result<()> {
        let wanted = match &t.shape {
            ShapeSpec::Plate { normal } => {
                unit_normal(&format!("{field}.shape.normal"), *normal)?;
                PenaltyKind::Nodes
            }
            ShapeSpec::Point => PenaltyKind::Distance,
            ShapeSpec::Box { size } => {
                for (a, v) in size.iter().enumerate() {
                    positive(&format!("{field}.shape.size[{a}]"), *v, "m")?;
                }
                PenaltyKind::Volume
            }
            ShapeSpec::Sphere { radius } => {
                positive(&format!("{field}.shape.radius"), *radius, "m")?;
                PenaltyKind::Volume
            }
            ShapeSpec::Capsule { radius, length } => {
                positive(&format!("{field}.shape.radius"), *radius, "m")?;
                non_negative(&format!("{field}.shape.length"), *length, "m")?;
                PenaltyKind::Volume
            }
            ShapeSpec::Mesh { path, scale } => {
                if path.trim().is_empty() {
                    return Err(Error::invalid(
                        format!("{field}.shape.path"),
                        "empty: give the STL file's path",
                    ));
                }
                if let Some(s) = scale {
                    positive(&format!("{field}.shape.scale"), *s, "m per file unit")?;
                }
                PenaltyKind::Volume
            }
        };
        if t.penalty != wanted {
            let why = match wanted {
                PenaltyKind::Nodes => "a plate takes penalty = \"nodes\"",
                PenaltyKind::Distance => {
                    "a point tool takes penalty = \"distance\" (it has no volume)"
                }
                PenaltyKind::Volume => {
                    "a solid tool takes penalty = \"volume\"; for the distance penalty use \
                     shape = { kind = \"point\" }"
                }
            };
            return Err(Error::invalid(
                format!("{field}.penalty"),
                format!(
                    "{:?} does not fit shape {:?}: {why}",
                    t.penalty,
                    t.shape.kind()
                ),
            ));
        }
        match (t.penalty, t.voxel) {
            (PenaltyKind::Volume, None) => {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    "the volume penalty needs a voxel edge in m, e.g. voxel = 0.0005",
                ));
            }
            (PenaltyKind::Volume, Some(v)) => positive(&format!("{field}.voxel"), v, "m")?,
            (_, Some(_)) => {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    "only volume-penalty tools take a voxel edge",
                ));
            }
            (_, None) => {}
        }
        if t.penalty != PenaltyKind::Nodes && self.object.divisions.contains(&0) {
            return Err(Error::invalid(
                format!("{field}.penalty"),
                "distance and volume penalties need a solid lattice (every axis with \
                 divisions > 0)",
            ));
        }
        if let Some(rows) = &t.orientation {
            let f = format!("{field}.orientation");
            if t.penalty == PenaltyKind::Nodes {
                return Err(Error::invalid(
                    f,
                    "a plate is oriented by its normal; orientation is for the other shapes",
                ));
            }
            let as_keys: Vec<[f64; 4]> = rows.iter().map(|r| [r[0], r[1], r[2], r[3]]).collect();
            keyframes(&f, &as_keys)?;
            for (i, r) in rows.iter().enumerate() {
                finite(&format!("{f}[{i}]"), r[4])?;
                let n = (r[1] * r[1] + r[2] * r[2] + r[3] * r[3] + r[4] * r[4]).sqrt();
                if n < 1e-12 {
                    return Err(Error::invalid(
                        format!("{f}[{i}]"),
                        "the quaternion [w, x, y, z] has zero length",
                    ));
                }
            }
        }
        Ok(())
    }

    fn validate_material(&self) -> Result<()> {
        let m = &self.material;
        let per_link = [m.k, m.c1, m.c2];
        let moduli = [m.young, m.eta1, m.eta2];
        let any_link = per_link.iter().any(Option::is_some);
        let any_mod = moduli.iter().any(Option::is_some);
        let (names, values, units) = match (any_link, any_mod) {
            (true, true) => {
                return Err(Error::invalid(
                    "material",
                    "give either per-link k, c1, c2 or moduli young, eta1, eta2, not both",
                ));
            }
            (false, false) => {
                return Err(Error::invalid(
                    "material",
                    "no parameters: give k, c1, c2 (per link) or young, eta1, eta2 (moduli)",
                ));
            }
            (true, false) => (["k", "c1", "c2"], per_link, ["N/m", "N*s/m", "N*s/m"]),
            (false, true) => (["young", "eta1", "eta2"], moduli, ["Pa", "Pa*s", "Pa*s"]),
        };
        let mut vals = [0.0; 3];
        for i in 0..3 {
            let field = format!("material.{}", names[i]);
            let v = values[i].ok_or_else(|| {
                Error::invalid(
                    &field,
                    format!("missing (the material needs all of {names:?})"),
                )
            })?;
            non_negative(&field, v, units[i])?;
            vals[i] = v;
        }
        if vals[1] + vals[2] <= 0.0 {
            return Err(Error::invalid(
                format!("material.{} + material.{}", names[1], names[2]),
                "must be positive: equation (3) divides by c1 + c2",
            ));
        }
        if any_mod && self.object.divisions.contains(&0) {
            return Err(Error::invalid(
                "material.young",
                "moduli need a 3D lattice (every axis with divisions > 0); give per-link \
                 k, c1, c2 for a flat or line lattice",
            ));
        }
        Ok(())
    }
}

fn finite(field: &str, v: f64) -> Result<()> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(Error::invalid(field, format!("{v} is not a finite number")))
    }
}

fn positive(field: &str, v: f64, unit: &str) -> Result<()> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{v} {unit} is not allowed: must be positive"),
        ))
    }
}

fn non_negative(field: &str, v: f64, unit: &str) -> Result<()> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(Error::invalid(
            field,
            format!("{v} {unit} is negative: must be zero or positive"),
        ))
    }
}

fn unit_normal(field: &str, n: [f64; 3]) -> Result<()> {
    for v in n {
        finite(field, v)?;
    }
    let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    if len < 1e-12 {
        return Err(Error::invalid(field, "the normal has zero length"));
    }
    Ok(())
}

fn unique_name<'a>(names: &mut Vec<&'a str>, name: &'a str, field: &str) -> Result<()> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(Error::invalid(
            format!("{field}.name"),
            format!("{name:?}: names must be non-empty and use only letters, digits, _ and -"),
        ));
    }
    if names.contains(&name) {
        return Err(Error::invalid(
            format!("{field}.name"),
            format!("{name:?} is used twice (tool and constraint names must be unique)"),
        ));
    }
    names.push(name);
    Ok(())
}

fn validate_selector(sel: &NodeSelector, nodes: u64, field: &str) -> Result<()> {
    match sel {
        NodeSelector::Named(s) => {
            if !matches!(s.as_str(), "all" | "-x" | "+x" | "-y" | "+y" | "-z" | "+z") {
                return Err(Error::invalid(
                    field,
                    format!(
                        "{s:?} is not a node set: use \"-x\", \"+x\", \"-y\", \"+y\", \"-z\", \"+z\", \"all\" or a list of indices"
                    ),
                ));
            }
        }
        NodeSelector::Indices(ix) => {
            if ix.is_empty() {
                return Err(Error::invalid(field, "the list of node indices is empty"));
            }
            if let Some(bad) = ix.iter().find(|&&i| i >= nodes) {
                return Err(Error::invalid(
                    field,
                    format!(
                        "node index {bad} is out of range: the lattice has {nodes} nodes (0..{})",
                        nodes - 1
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn keyframes(field: &str, rows: &[[f64; 4]]) -> Result<()> {
    if rows.is_empty() {
        return Err(Error::invalid(
            field,
            "needs at least one keyframe [t, x, y, z]",
        ));
    }
    for (i, r) in rows.iter().enumerate() {
        for v in r {
            finite(&format!("{field}[{i}]"), *v)?;
        }
        if r[0] < 0.0 {
            return Err(Error::invalid(
                format!("{field}[{i}]"),
                format!("time {} s is negative", r[0]),
            ));
        }
        if i > 0 && r[0] <= rows[i - 1][0] {
            return Err(Error::invalid(
                format!("{field}[{i}]"),
                format!(
                    "keyframes out of order: t = {} s does not come after t = {} s",
                    r[0],
                    rows[i - 1][0]
                ),
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_is_valid_and_round_trips() {
        let s = Scene::default_scene();
        assert_eq!(s.object.divisions, [10, 5, 7]);
        assert_eq!(s.tools.len(), 2);
        let again = Scene::from_toml_str(&s.to_toml(), "roundtrip").unwrap();
        assert_eq!(s, again);
        assert_eq!(s.steps_per_sample(), 10);
        assert_eq!(s.sample_count(), 5000);
    }
}
