//! The model a scene describes: [`Model::from_scene`] (links, masses, plates, contact
//! tools, constraints, floor, integrator) and the node selectors of constraints.

use std::sync::Arc;

use glam::DVec3;

use super::validate::num;
use super::{
    ConstraintKind, FrictionSpec, MAX_AUTO_SUBSTEPS, NodeSelector, PenaltyKind, Scene, ShapeSpec,
    ToolSpec,
};
use crate::contact::shape::{MAX_TOOL_VOXELS, MAX_VOXELS_PER_AXIS, Shape};
use crate::error::{Error, Result};
use crate::keyframes::{OrientationTrack, Track};
use crate::model::{
    Constraint, ContactKind, ContactTool, Floor, Grid, Integrator, IntegratorKind, Lattice,
    LinkCoeffs, LinkParams, Model, Plate, SolvePrecision, ToolSlot, VolumeTerm, lattice,
    neighbourhood_factor, weights,
};

impl Model {
    /// Builds the model, refusing lattices over the scene's memory budget before
    /// allocating anything large. `substeps = "auto"` is resolved here: the fewest
    /// substeps that keep the explicit step under 0.9 of the critical step estimated from
    /// the model at one substep (`model::stability`).
    pub fn from_scene(scene: &Scene) -> Result<Model> {
        let Some(n) = scene.simulation.substeps.count() else {
            let one = Model::with_substeps(scene, 1, true)?;
            let crit = crate::model::stability::critical_step_s(&one);
            let n = (scene.simulation.dt / (0.9 * crit)).ceil().max(1.0);
            if n.is_nan() || n > MAX_AUTO_SUBSTEPS as f64 {
                return Err(Error::invalid(
                    "simulation.substeps",
                    format!(
                        "\"auto\" would need {n:.0} substeps per dt = {} s (critical step \
                         {crit:.3e} s), over {MAX_AUTO_SUBSTEPS}: use a smaller dt, fewer \
                         divisions, heavier points or softer links",
                        scene.simulation.dt
                    ),
                ));
            }
            return Model::with_substeps(scene, n as u64, true);
        };
        Model::with_substeps(scene, n, false)
    }

    /// The model with `substeps` substeps per `dt`.
    fn with_substeps(scene: &Scene, substeps: u64, auto: bool) -> Result<Model> {
        let h_s = scene.simulation.dt / substeps as f64;
        let o = &scene.object;
        let counts = lattice::counts(o.divisions, o.neighbours);
        let mut needed = lattice::memory_estimate_bytes(counts.0, counts.2);
        if scene.simulation.integrator == IntegratorKind::Implicit {
            // The implicit work space: per link slot the weight and the predicted force's
            // three planes in f64, and the system's a and b, in f64 or, with the f32
            // solve, in f32 (src/cpu/kernels/cg_planes.rs PlaneSystem); per node eight
            // solver vectors, the free mask and the padded displacement and input planes
            // (src/cpu/kernels/implicit_common.rs).
            let per_slot = match scene.simulation.solve_precision {
                SolvePrecision::F32 => 4 * 8 + 2 * 4,
                SolvePrecision::F64 => 6 * 8,
            };
            needed += (counts.2 * per_slot + counts.0 * 11 * 24) as f64;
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
        let weights = scene.material.link_weights;
        let offset_share_bits = lattice
            .offsets
            .iter()
            .map(|&d| weights::link_share_bits(d, weights))
            .collect();
        let mut plates = Vec::new();
        let mut contact_tools = Vec::new();
        let mut tool_slots = Vec::new();
        for (i, t) in scene.tools.iter().enumerate() {
            if let ShapeSpec::Plate { normal } = t.shape {
                tool_slots.push(ToolSlot::Plate(plates.len()));
                let normal = normalise(normal);
                plates.push(Plate {
                    name: t.name.clone(),
                    normal,
                    track: Track::new(&t.keyframes),
                    lambda: t.lambda,
                    mu: t.mu,
                    share_bits: weights::plane_share_bits(normal, weights),
                    friction: t.friction.as_ref().map(FrictionSpec::friction),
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
            share_bits: weights::plane_share_bits(normalise(f.normal), weights),
            friction: f.friction.as_ref().map(FrictionSpec::friction),
        });
        let grid = Grid::of(&lattice);
        let volume = match (grid, m.bulk, m.bulk_viscosity) {
            (_, None, None) => None,
            (Some(g), bulk, visc) => Some(VolumeTerm {
                bulk_pa: bulk.unwrap_or(0.0),
                bulk_viscosity_pa_s: visc.unwrap_or(0.0),
                rest_volume_m3: g.spacing_m.x * g.spacing_m.y * g.spacing_m.z,
            }),
            (None, ..) => {
                return Err(Error::invalid(
                    "material.bulk",
                    "the volume term needs a 3D lattice (every axis with divisions > 0)",
                ));
            }
        };
        Ok(Model {
            volume,
            grid,
            lattice,
            coeffs: LinkCoeffs::new(&params, h_s),
            params,
            link_weights: weights,
            offset_share_bits,
            constraints,
            plates,
            contact_tools,
            tool_slots,
            floor,
            gravity: scene.simulation.gravity.acceleration(),
            h_s,
            substeps,
            substeps_auto: auto,
            steps_per_sample: scene.dts_per_sample() * substeps,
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
                solve_precision: scene.simulation.solve_precision,
            },
        })
    }
}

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
            let mesh = scene
                .meshes
                .get(&scene.resolve_path(path), scale.unwrap_or(1.0))?;
            Shape::Mesh(mesh)
        }
    };
    /// Voxels a volume tool's voxel edge must fit across the tool's smallest extent.
    const MIN_VOXELS_ACROSS: f64 = 2.0;
    /// Triangle-column tests a mesh's voxelisation may take (about a second per 1e8).
    const MAX_MESH_COLUMN_TESTS: f64 = 2e10;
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
            // A voxel must resolve the tool: at least MIN_VOXELS_ACROSS across its
            // smallest extent (box edge, sphere or capsule diameter, a mesh's bounding box).
            let smallest = 2.0 * shape.half_extents_m().min_element();
            if voxel > smallest / MIN_VOXELS_ACROSS {
                return Err(Error::invalid(
                    format!("{field}.voxel"),
                    format!(
                        "{} m does not resolve the {} ({} m across at its smallest): at least \
                         {MIN_VOXELS_ACROSS} voxels across it, voxel <= {} m",
                        num(voxel),
                        t.shape.kind(),
                        num(smallest),
                        num(smallest / MIN_VOXELS_ACROSS)
                    ),
                ));
            }
            // A mesh is voxelised one ray per column of voxels: its cost is each
            // triangle's count of columns under its bounding box, plus the voxels.
            if let Shape::Mesh(m) = &shape {
                let work = m.column_work(dims.map(|d| d as u32), voxel);
                if work > MAX_MESH_COLUMN_TESTS {
                    return Err(Error::invalid(
                        format!("{field}.voxel"),
                        format!(
                            "voxelising {} triangles takes {work:.3e} triangle-column tests at \
                             {voxel} m, over {MAX_MESH_COLUMN_TESTS:.0e} (minutes): use a \
                             larger voxel or a simpler mesh",
                            m.triangles.len()
                        ),
                    ));
                }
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
        friction: t.friction.as_ref().map(FrictionSpec::friction),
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
