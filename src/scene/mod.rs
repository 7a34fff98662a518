//! Scene files: the TOML schema (serde), its validation and the embedded default scene.
//!
//! The key names and meanings documented in docs/scene-format.md are a stable contract with users'
//! files: keys may be added, never renamed. Unknown keys are an error that names the key
//! and its line.

pub mod bounds;
mod build;
pub mod load;
pub(crate) mod validate;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::model::Friction;
pub use crate::model::{
    IntegratorKind, LinkWeights, MassDistribution, Neighbourhood, SolvePrecision,
};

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
    /// Tool meshes already read (shared by clones), so that every model built from the
    /// scene (two for `substeps = "auto"`, one per run) reads each file once.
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
    /// Bulk modulus of the volume term, Pa: per cell a pressure `bulk (1 - J)`, `J` the
    /// cell's volume over its rest volume (absent: no volume term, today's model).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bulk: Option<f64>,
    /// Bulk viscosity of the volume term, Pa*s: the pressure `-bulk_viscosity dJ/dt`
    /// (absent: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bulk_viscosity: Option<f64>,
    /// How links in the boundary planes (and node penalties on the surface) are weighted:
    /// `"cell"` (default) or `"uniform"` (the paper's literal choice).
    #[serde(default)]
    pub link_weights: LinkWeights,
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
    /// Friction of the tool on the object (a plate: on each surface node it touches; a
    /// distance or volume tool: one anchor at its contact): a Coulomb coefficient or
    /// `"stick"` (absent: friction-free).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<FrictionSpec>,
}

/// `friction = 0.4` (Coulomb's coefficient, dimensionless: a node sticks while the
/// tangential force is under 0.4 times the normal one, and slides at that force otherwise)
/// or `friction = "stick"` (bonded while in contact).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a friction coefficient (a number >= 0) or \"stick\""
)]
pub enum FrictionSpec {
    /// Coulomb's coefficient.
    Coulomb(f64),
    /// `"stick"`.
    Named(String),
}

impl FrictionSpec {
    /// The model's friction for this setting (`"stick"` is an infinite coefficient:
    /// bonded while in contact).
    pub fn friction(&self) -> Friction {
        Friction {
            coefficient: match self {
                FrictionSpec::Coulomb(c) => *c,
                FrictionSpec::Named(_) => f64::INFINITY,
            },
        }
    }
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

/// `[floor]`: a rigid plane with penalty contact, friction-free unless `friction` is given.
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
    /// Friction with the surface nodes it touches (absent: friction-free).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<FrictionSpec>,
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
    /// its estimated critical step (resolved when the model is built: [`Model::substeps`](crate::Model::substeps)). Default 1.
    #[serde(default)]
    pub substeps: Substeps,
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
    /// Implicit integrator on the CPU: `"f64"` (default, the reference) or `"f32"` (the
    /// solve's matrix products in f32, about 1.8 times as fast; needs `tolerance` of at
    /// least 1e-5). The GPU's solve is f32 either way.
    #[serde(default, skip_serializing_if = "is_default_precision")]
    pub solve_precision: SolvePrecision,
}

fn is_default_precision(p: &SolvePrecision) -> bool {
    *p == SolvePrecision::F64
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
    /// Chosen from the critical step when the model is built.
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
    /// The count the scene gives (`None` for `"auto"`, which the model resolves).
    pub fn count(&self) -> Option<u64> {
        match *self {
            Substeps::Count(n) => Some(n),
            Substeps::Auto(_) => None,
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
    /// How the device drives the tool: `"direct"` (default: the tool is where the device
    /// is, the hand feels the contact) or `"virtual"` (a virtual coupling: a spring-damper
    /// between the device and a simulated tool, the hand feels the coupling).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coupling: Option<CouplingKind>,
    /// Whether the virtual coupling's port is watched by the time-domain passivity
    /// controller (default true). Off, its passivity rests on the coupling's damper alone:
    /// with the default tool mass that is far inside the sampled spring-damper's passive
    /// region (b > K T / 2), with a very light tool (under K T^2 / 16) it is not.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub passivity_control: Option<bool>,
    /// The virtual coupling's simulated tool mass, kg (default: the mass that puts the
    /// coupling's natural frequency at a tenth of the servo rate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool_mass: Option<f64>,
    /// Largest torque sent to a device with torque output, N*m (default and upper bound:
    /// the device's peak torque).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_torque: Option<f64>,
    /// The button (1, 2, ... as the device numbers them; 0 for none) that clutches while
    /// held: the stylus moves without the tool, and the workspace is re-indexed on release
    /// (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clutch_button: Option<u32>,
    /// The button that toggles the force off and on (default 2; 0 for none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pause_button: Option<u32>,
    /// What a session does when the physics falls behind real time: `"slow"` (default:
    /// it drops the backlog, so simulated time runs slower than real time, the tool
    /// jumps to the device's newest pose, and the skipped time is counted and shown) or
    /// `"stop"` (the hard limit: more than `max_lag` behind zeroes the force and ends the
    /// session).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_lag: Option<LagPolicy>,
}

/// `[haptic] on_lag`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LagPolicy {
    /// Drop the backlog and go on (simulated time slower than real time).
    Slow,
    /// Fault and end the session.
    Stop,
}

/// `[haptic] coupling`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CouplingKind {
    /// The tool is where the device is.
    Direct,
    /// A spring-damper to a simulated tool.
    Virtual,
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

    /// `dt`s per output sample (validated to be a whole number >= 1); the model's
    /// [`steps_per_sample`](crate::Model::steps_per_sample) counts its substeps too.
    pub fn dts_per_sample(&self) -> u64 {
        let ratio = self.sample_interval_s() / self.simulation.dt;
        (ratio.round() as u64).max(1)
    }

    /// Number of output samples after t = 0 (the record has this many rows plus one): the
    /// whole sample intervals in the duration.
    pub fn sample_count(&self) -> u64 {
        // The last sample is at or before the duration (a ratio within 1e-6 of a whole
        // number is that number: 5 / 1e-3 in floating point is not quite 5000).
        let n = self.simulation.duration / self.sample_interval_s();
        let whole = n.round();
        if (n - whole).abs() <= 1e-6 * n.max(1.0) {
            whole as u64
        } else {
            n.floor() as u64
        }
    }

    /// The keyframe times of every tool and constraint, s, sorted, each once (to the
    /// microsecond): the corners where a scripted motion changes its velocity.
    pub fn keyframe_corners_s(&self) -> Vec<f64> {
        let mut t: Vec<i64> = self
            .tools
            .iter()
            .flat_map(|t| t.keyframes.iter().map(|k| k[0]))
            .chain(
                self.constraints
                    .iter()
                    .flat_map(|c| c.keyframes.iter().flatten().map(|k| k[0])),
            )
            .map(|t| (t * 1e6).round() as i64)
            .collect();
        t.sort_unstable();
        t.dedup();
        t.into_iter().map(|us| us as f64 * 1e-6).collect()
    }

    /// Memory budget, bytes.
    pub fn memory_budget_bytes(&self) -> f64 {
        self.simulation
            .memory_budget
            .unwrap_or(DEFAULT_MEMORY_BUDGET_BYTES)
    }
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
        assert_eq!(s.dts_per_sample(), 10);
        assert_eq!(s.sample_count(), 5000);
    }
}
