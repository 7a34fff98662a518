//! The lattice structure model (PAPER.md section 2) and the three-element link law
//! (section 1). Backend-independent: nothing here knows about threads or GPUs.

pub mod lattice;
pub mod link;
pub mod stability;

pub use lattice::Lattice;
pub use link::{LinkCoeffs, LinkParams, three_element_step};

use std::sync::Arc;

use glam::DVec3;

use crate::contact::ToolPose;
use crate::contact::geom::Grid;
use crate::contact::shape::{MAX_TOOL_VOXELS, MAX_VOXELS_PER_AXIS, Shape, ToolVoxels};
use crate::error::{Error, Result};
use crate::keyframes::{OrientationTrack, Track};
use crate::scene::{
    ConstraintKind, IntegratorKind, NodeSelector, PenaltyKind, Scene, ShapeSpec, ToolSpec,
};

/// Neighbourhood factor `beta` such that a cubic lattice with equal per-link springs `k`
/// and spacing `h` has the uniaxial Young's modulus `E = beta * k / h` (derived from the
/// lattice's elastic tensor `C_ijkl = (1/h^3) sum_links k L^2 n_i n_j n_k n_l`; see README).
pub fn neighbourhood_factor(n: crate::scene::Neighbourhood) -> f64 {
    match n {
        crate::scene::Neighbourhood::Axis => 1.0,
        crate::scene::Neighbourhood::Face => 2.5,
        crate::scene::Neighbourhood::Full => 2.7,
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
}

/// Everything a stepper needs, derived once from a validated scene.
#[derive(Debug, Clone)]
pub struct Model {
    /// Geometry, links, masses.
    pub lattice: Lattice,
    /// Per-link three-element parameters (uniform over the lattice).
    pub params: LinkParams,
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
    /// Integrator step, s.
    pub h_s: f64,
    /// For each node, `0` when free or `1 + constraint index` when constrained.
    pub node_constraint: Vec<u32>,
    /// The time integrator and its solver settings.
    pub integrator: Integrator,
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
}

impl Integrator {
    /// Whether the implicit integrator is selected.
    pub fn is_implicit(&self) -> bool {
        self.kind == IntegratorKind::Implicit
    }
}

impl Model {
    /// Builds the model, refusing lattices over the scene's memory budget before
    /// allocating anything large.
    pub fn from_scene(scene: &Scene) -> Result<Model> {
        let o = &scene.object;
        let counts = lattice::counts(o.divisions, o.neighbours);
        let mut needed = lattice::memory_estimate_bytes(counts.0, counts.2);
        if scene.simulation.integrator == IntegratorKind::Implicit {
            // The implicit work space: per link slot its system data and predicted force,
            // per node seven solver vectors (src/cpu/implicit.rs).
            needed += (counts.2 * 56 + counts.0 * 7 * 24) as f64;
        }
        let budget = scene.memory_budget_bytes();
        if needed > budget || counts.0 >= u32::MAX as u64 || counts.2 >= u32::MAX as u64 {
            return Err(Error::TooLarge {
                nodes: counts.0,
                links: counts.1,
                needed_mib: needed / 1048576.0,
                budget_mib: budget / 1048576.0,
            });
        }
        let lattice = Lattice::new(
            o.size,
            o.divisions,
            o.neighbours,
            o.mass,
            o.mass_distribution,
        );
        let m = &scene.material;
        let params = match (m.k, m.c1, m.c2) {
            (Some(k), Some(c1), Some(c2)) => LinkParams { k, c1, c2 },
            _ => {
                let h = lattice.mean_spacing_m();
                let beta = neighbourhood_factor(o.neighbours);
                let f = h / beta;
                LinkParams {
                    k: m.young.unwrap_or(0.0) * f,
                    c1: m.eta1.unwrap_or(0.0) * f,
                    c2: m.eta2.unwrap_or(0.0) * f,
                }
            }
        };

        let mut node_constraint = vec![0u32; lattice.node_count()];
        let mut constraints = Vec::new();
        for (ci, c) in scene.constraints.iter().enumerate() {
            let nodes = lattice.select(&c.nodes);
            for &n in &nodes {
                let slot = &mut node_constraint[n as usize];
                if *slot != 0 {
                    let other = &scene.constraints[*slot as usize - 1].name;
                    return Err(Error::invalid(
                        format!("constraint[{ci}] ({}).nodes", c.name),
                        format!(
                            "node {n} is already constrained by {other:?}; a node may belong to one constraint only"
                        ),
                    ));
                }
                *slot = ci as u32 + 1;
            }
            let track = match c.kind {
                ConstraintKind::Fixed => Track::constant([0.0; 3]),
                ConstraintKind::Moving => Track::new(c.keyframes.as_deref().unwrap_or(&[])),
            };
            constraints.push(Constraint {
                name: c.name.clone(),
                nodes,
                track,
            });
        }
        let mut plates = Vec::new();
        let mut contact_tools = Vec::new();
        let mut tool_slots = Vec::new();
        for (i, t) in scene.tools.iter().enumerate() {
            if let ShapeSpec::Plate { normal } = t.shape {
                tool_slots.push(ToolSlot::Plate(plates.len()));
                plates.push(Plate {
                    name: t.name.clone(),
                    normal: normalise(normal),
                    track: Track::new(&t.keyframes),
                    lambda: t.lambda,
                    mu: t.mu,
                });
            } else {
                tool_slots.push(ToolSlot::Contact(contact_tools.len()));
                contact_tools.push(contact_tool(scene, i, t)?);
            }
        }
        let floor = scene.floor.as_ref().map(|f| Floor {
            point: f.point,
            normal: normalise(f.normal),
            lambda: f.lambda,
            mu: f.mu,
        });
        Ok(Model {
            grid: Grid::of(&lattice),
            lattice,
            coeffs: LinkCoeffs::new(&params, scene.step_s()),
            params,
            constraints,
            plates,
            contact_tools,
            tool_slots,
            floor,
            gravity: scene.simulation.gravity.acceleration(),
            h_s: scene.step_s(),
            node_constraint,
            integrator: Integrator {
                kind: scene.simulation.integrator,
                tolerance: scene
                    .simulation
                    .tolerance
                    .unwrap_or(crate::scene::DEFAULT_TOLERANCE),
                max_iterations: scene
                    .simulation
                    .max_iterations
                    .unwrap_or(crate::scene::DEFAULT_MAX_ITERATIONS),
            },
        })
    }
}

impl Model {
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
}

/// Builds scene tool `i` (a distance or volume tool): its shape (loading a mesh) and, for
/// the volume penalty, its voxels, refusing a voxel edge that gives no voxel or too many.
fn contact_tool(scene: &Scene, i: usize, t: &ToolSpec) -> Result<ContactTool> {
    let field = format!("tool[{i}] ({})", t.name);
    let shape = match &t.shape {
        ShapeSpec::Plate { .. } => unreachable!("plates are built apart"),
        ShapeSpec::Point => Shape::Point,
        ShapeSpec::Box { size } => Shape::Box {
            half_m: 0.5 * DVec3::from_array(*size),
        },
        ShapeSpec::Sphere { radius } => Shape::Sphere { radius_m: *radius },
        ShapeSpec::Capsule { radius, length } => Shape::Capsule {
            radius_m: *radius,
            half_length_m: 0.5 * length,
        },
        ShapeSpec::Mesh { path, scale } => {
            let mesh =
                crate::contact::mesh::load_stl(&scene.resolve_path(path), scale.unwrap_or(1.0))?;
            Shape::Mesh(Arc::new(mesh))
        }
    };
    let kind = match t.penalty {
        PenaltyKind::Volume => {
            let voxel = t.voxel.unwrap_or(f64::NAN);
            let dims = shape.voxel_dims(voxel);
            let total = dims.iter().fold(1u64, |a, &d| a.saturating_mul(d));
            if total > MAX_TOOL_VOXELS || dims.iter().any(|&d| d > MAX_VOXELS_PER_AXIS) {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    format!(
                        "{voxel} m gives a {}x{}x{} voxel grid, over the limit of {MAX_TOOL_VOXELS} \
                         voxels ({MAX_VOXELS_PER_AXIS} per axis): use a larger voxel",
                        dims[0], dims[1], dims[2]
                    ),
                ));
            }
            if let Shape::Mesh(m) = &shape
                && (m.triangles.len() as u64).saturating_mul(total) > 20_000_000_000
            {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    format!(
                        "voxelising {} triangles into {total} voxels is too slow: use a larger \
                         voxel or a simpler mesh",
                        m.triangles.len()
                    ),
                ));
            }
            let voxels = shape.voxelise(voxel);
            if voxels.voxels.is_empty() {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    format!("{voxel} m is too coarse: no voxel centre falls inside the tool"),
                ));
            }
            ContactKind::Volume(Arc::new(voxels))
        }
        _ => ContactKind::Distance,
    };
    Ok(ContactTool {
        name: t.name.clone(),
        shape,
        kind,
        track: Track::new(&t.keyframes),
        orientation: t
            .orientation
            .as_deref()
            .map(OrientationTrack::new)
            .unwrap_or_else(OrientationTrack::identity),
        lambda: t.lambda,
        mu: t.mu,
    })
}

fn normalise(n: [f64; 3]) -> [f64; 3] {
    let l = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    [n[0] / l, n[1] / l, n[2] / l]
}

impl Lattice {
    /// The nodes a selector names, ascending without duplicates.
    pub fn select(&self, sel: &NodeSelector) -> Vec<u32> {
        let n = self.divisions;
        let mut out: Vec<u32> = match sel {
            NodeSelector::Indices(ix) => ix.iter().map(|&i| i as u32).collect(),
            NodeSelector::Named(name) => {
                let (axis, at_max) = match name.as_str() {
                    "-x" => (0, false),
                    "+x" => (0, true),
                    "-y" => (1, false),
                    "+y" => (1, true),
                    "-z" => (2, false),
                    "+z" => (2, true),
                    _ => return (0..self.node_count() as u32).collect(),
                };
                let want = if at_max { n[axis] as u32 } else { 0 };
                (0..self.node_count() as u32)
                    .filter(|&i| self.grid_index(i)[axis] == want)
                    .collect()
            }
        };
        out.sort_unstable();
        out.dedup();
        out
    }
}
