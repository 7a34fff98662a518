//! The lattice structure model (PAPER.md section 2) and the three-element link law
//! (section 1). Backend-independent: nothing here knows about threads or GPUs.

pub mod lattice;
pub mod link;
pub mod stability;

pub use lattice::Lattice;
pub use link::{LinkCoeffs, LinkParams, three_element_step};

use crate::error::{Error, Result};
use crate::keyframes::Track;
use crate::scene::{ConstraintKind, NodeSelector, Scene, ShapeSpec};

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
    /// Plate tools in scene order.
    pub plates: Vec<Plate>,
    /// Optional floor.
    pub floor: Option<Floor>,
    /// Gravity, m/s^2, when on.
    pub gravity: Option<[f64; 3]>,
    /// Integrator step, s.
    pub h_s: f64,
    /// For each node, `0` when free or `1 + constraint index` when constrained.
    pub node_constraint: Vec<u32>,
}

impl Model {
    /// Builds the model, refusing lattices over the scene's memory budget before
    /// allocating anything large.
    pub fn from_scene(scene: &Scene) -> Result<Model> {
        let o = &scene.object;
        let counts = lattice::counts(o.divisions, o.neighbours);
        let needed = lattice::memory_estimate_bytes(counts.0, counts.2);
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
        let plates = scene
            .tools
            .iter()
            .map(|t| {
                let ShapeSpec::Plate { normal } = t.shape;
                Plate {
                    name: t.name.clone(),
                    normal: normalise(normal),
                    track: Track::new(&t.keyframes),
                    lambda: t.lambda,
                    mu: t.mu,
                }
            })
            .collect();
        let floor = scene.floor.as_ref().map(|f| Floor {
            point: f.point,
            normal: normalise(f.normal),
            lambda: f.lambda,
            mu: f.mu,
        });
        Ok(Model {
            lattice,
            coeffs: LinkCoeffs::new(&params, scene.step_s()),
            params,
            constraints,
            plates,
            floor,
            gravity: scene.simulation.gravity.acceleration(),
            h_s: scene.step_s(),
            node_constraint,
        })
    }
}

impl Model {
    /// Whether any contact (a tool or the floor) acts on the surface nodes.
    pub fn has_contact(&self) -> bool {
        !self.plates.is_empty() || self.floor.is_some()
    }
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
