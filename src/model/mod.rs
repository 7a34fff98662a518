//! The lattice structure model (PAPER.md section 2) and the three-element link law
//! (section 1). Backend-independent: nothing here knows about threads or GPUs.

pub mod grid;
pub mod kinds;
pub mod lattice;
pub mod link;
pub mod stability;
pub mod volume;
pub mod weights;

pub use grid::Grid;
pub use kinds::{
    F32_SOLVE_MIN_TOLERANCE, IntegratorKind, LinkWeights, MassDistribution, Neighbourhood,
    SolvePrecision,
};
pub use lattice::Lattice;
pub use link::{LinkCoeffs, LinkParams, three_element_step};
pub use volume::VolumeTerm;

use std::sync::Arc;

use glam::DVec3;

use crate::contact::ToolPose;

use crate::contact::shape::{Shape, ToolVoxels};
use crate::keyframes::{OrientationTrack, Track};

/// Neighbourhood factor `beta` such that a cubic lattice with equal per-link springs `k`
/// and spacing `h` has the uniaxial Young's modulus `E = beta * k / h` (derived from the
/// lattice's elastic tensor `C_ijkl = (1/h^3) sum_links k L^2 n_i n_j n_k n_l`; see docs/model.md).
pub fn neighbourhood_factor(n: Neighbourhood) -> f64 {
    match n {
        Neighbourhood::Axis => 1.0,
        Neighbourhood::Face => 2.5,
        Neighbourhood::Full => 2.7,
    }
}

/// A constraint ready to apply: its node list and its displacement track.
#[derive(Debug, Clone)]
pub struct Constraint {
    /// Name from the scene.
    pub name: String,
    /// Node indices, ascending, no duplicates.
    pub nodes: Vec<u32>,
    /// Displacement from rest, m, over time (constant zero for `fixed`).
    pub track: Track,
}

/// A kinematic plate tool ready to apply.
#[derive(Debug, Clone)]
pub struct Plate {
    /// Name from the scene.
    pub name: String,
    /// Unit normal pointing from the plate into the object (the push direction).
    pub normal: [f64; 3],
    /// Position of a point on the plate over time, m.
    pub track: Track,
    /// Penalty stiffness per node, N/m.
    pub lambda: f64,
    /// Penalty damping per node, N*s/m.
    pub mu: f64,
    /// The boundary bits that halve its penalty on a node ([`weights::plane_share_bits`]).
    pub share_bits: u32,
    /// Friction with the nodes it touches (`None`: friction-free).
    pub friction: Option<Friction>,
}

/// Friction of a plane (a plate or the floor) on a surface node in contact: a tangential
/// anchor spring (the node's penalty `lambda`, with its damper `mu`) from the point where
/// the node touched down, holding while its force is under `coefficient` times the normal
/// force; beyond, the node slides at that force and the anchor follows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Friction {
    /// Coulomb's coefficient (infinite for `"stick"`: bonded while in contact).
    pub coefficient: f64,
}

/// How a [`ContactTool`] computes its penalty.
#[derive(Debug, Clone, PartialEq)]
pub enum ContactKind {
    /// The distance penalty (the tool is a point).
    Distance,
    /// The volume penalty with the tool's voxels.
    Volume(Arc<ToolVoxels>),
}

/// A rigid tool with the distance or volume penalty, ready to apply.
#[derive(Debug, Clone, PartialEq)]
pub struct ContactTool {
    /// Name from the scene.
    pub name: String,
    /// Its shape, in its own frame.
    pub shape: Shape,
    /// Penalty method and its data.
    pub kind: ContactKind,
    /// Position of the shape's centre over time, m.
    pub track: Track,
    /// Orientation over time.
    pub orientation: OrientationTrack,
    /// Penalty stiffness: N/m (distance) or N/m^3 (volume).
    pub lambda: f64,
    /// Penalty damping, N*s/m.
    pub mu: f64,
    /// Friction with the object (`None`: friction-free): one anchor per tool, the tool's
    /// contact point held to a material point of the object (see
    /// [`crate::cpu::kernels::contact_force::tool_friction`]).
    pub friction: Option<Friction>,
}

impl ContactTool {
    /// The keyframed pose at `t_s`, with the chord velocity over the step `h_s` (s) that
    /// ended there (symplectic Euler's velocity).
    pub fn pose_at(&self, t_s: f64, h_s: f64) -> ToolPose {
        ToolPose {
            position_m: DVec3::from_array(self.track.at(t_s)),
            velocity_m_s: DVec3::from_array(self.track.chord_velocity(t_s - h_s, h_s)),
            rotation: self.orientation.at(t_s),
        }
    }

    /// The voxels of a volume tool.
    pub fn voxels(&self) -> Option<&ToolVoxels> {
        match &self.kind {
            ContactKind::Volume(v) => Some(v),
            ContactKind::Distance => None,
        }
    }
}

/// Where a scene tool lives in the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ToolSlot {
    /// `Model::plates[i]`.
    Plate(usize),
    /// `Model::contact_tools[i]`.
    Contact(usize),
}

/// A static floor plane.
#[derive(Debug, Clone)]
pub struct Floor {
    /// A point on the plane, m.
    pub point: [f64; 3],
    /// Unit normal towards the object side.
    pub normal: [f64; 3],
    /// Penalty stiffness per node, N/m.
    pub lambda: f64,
    /// Penalty damping per node, N*s/m.
    pub mu: f64,
    /// The boundary bits that halve its penalty on a node ([`weights::plane_share_bits`]).
    pub share_bits: u32,
    /// Friction with the nodes it touches (`None`: friction-free).
    pub friction: Option<Friction>,
}

/// Everything a stepper needs, derived once from a validated scene.
#[derive(Debug, Clone)]
pub struct Model {
    /// Geometry, links, masses.
    pub lattice: Lattice,
    /// The three-element parameters of an interior link (boundary links get their cells'
    /// shares of them, see [`weights`]).
    pub params: LinkParams,
    /// How links and node penalties are weighted.
    pub link_weights: LinkWeights,
    /// Per forward offset, the boundary bits that halve its links
    /// ([`weights::link_share_bits`]).
    pub offset_share_bits: Vec<u32>,
    /// The link law's coefficients for `params` and `h_s`.
    pub coeffs: LinkCoeffs,
    /// Constraints in scene order.
    pub constraints: Vec<Constraint>,
    /// Plate tools (penalty `nodes`) in scene order.
    pub plates: Vec<Plate>,
    /// Distance and volume tools in scene order.
    pub contact_tools: Vec<ContactTool>,
    /// Per scene tool, where it went.
    pub tool_slots: Vec<ToolSlot>,
    /// The lattice's grid, for contact (`None` for flat and line lattices).
    pub grid: Option<Grid>,
    /// Optional floor.
    pub floor: Option<Floor>,
    /// Gravity, m/s^2, when on.
    pub gravity: Option<[f64; 3]>,
    /// Integrator step, s: `dt / substeps`.
    pub h_s: f64,
    /// Substeps per `dt` (resolved when the scene said `"auto"`).
    pub substeps: u64,
    /// Whether the scene's `substeps` was `"auto"`.
    pub substeps_auto: bool,
    /// Integration steps per output sample (`output.every / dt` times the substeps).
    pub steps_per_sample: u64,
    /// For each node, `0` when free or `1 + constraint index` when constrained.
    pub node_constraint: Vec<u32>,
    /// The time integrator and its solver settings.
    pub integrator: Integrator,
    /// The cells' volume term (`None`: no cell pass at all).
    pub volume: Option<VolumeTerm>,
}

/// The time integrator of a model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integrator {
    /// Symplectic or implicit.
    pub kind: IntegratorKind,
    /// Implicit: the linear solve stops at this relative residual (dimensionless).
    pub tolerance: f64,
    /// Implicit: conjugate-gradient iterations per step at most.
    pub max_iterations: u32,
    /// Implicit, CPU: the arithmetic of the solve's matrix products.
    pub solve_precision: SolvePrecision,
}

impl Integrator {
    /// Whether the implicit integrator is selected.
    pub fn is_implicit(&self) -> bool {
        self.kind == IntegratorKind::Implicit
    }
}

impl Model {
    /// The weight of the link in slot `(a, o)` (1 for an interior link).
    #[inline]
    pub fn link_weight(&self, a: usize, o: usize) -> f64 {
        weights::share(self.lattice.node_mask[a], self.offset_share_bits[o])
    }

    /// Whether any plate or the floor has friction (then every node keeps an anchor per
    /// plane: the plates in order, then the floor).
    pub fn has_friction(&self) -> bool {
        self.plates.iter().any(|p| p.friction.is_some())
            || self.floor.as_ref().is_some_and(|f| f.friction.is_some())
    }

    /// Planes (plates, then the floor) that keep a friction anchor per node.
    pub fn plane_count(&self) -> usize {
        self.plates.len() + self.floor.is_some() as usize
    }

    /// Whether any node-wise contact (a plate or the floor) acts on the surface nodes.
    pub fn has_contact(&self) -> bool {
        !self.plates.is_empty() || self.floor.is_some()
    }

    /// Number of tools in the scene (plates and contact tools).
    pub fn tool_count(&self) -> usize {
        self.tool_slots.len()
    }

    /// Scene-order names of the tools.
    pub fn tool_names(&self) -> Vec<&str> {
        self.tool_slots
            .iter()
            .map(|s| match *s {
                ToolSlot::Plate(i) => self.plates[i].name.as_str(),
                ToolSlot::Contact(i) => self.contact_tools[i].name.as_str(),
            })
            .collect()
    }

    /// The unit of tool `tool`'s penalty stiffness `lambda` (in scene tool order): N/m per
    /// node for a plate, N/m for the distance penalty, N/m^3 for the volume penalty.
    pub fn lambda_unit(&self, tool: usize) -> &'static str {
        match self.tool_slots.get(tool) {
            Some(ToolSlot::Contact(i)) => match self.contact_tools[*i].kind {
                ContactKind::Volume(_) => "N/m^3",
                ContactKind::Distance => "N/m",
            },
            Some(ToolSlot::Plate(_)) => "N/m per node",
            None => "",
        }
    }
}
