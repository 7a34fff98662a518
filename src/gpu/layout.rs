//! `#[repr(C)]` host mirrors of the WGSL structs in `shaders/common.wgsl`, with explicit
//! padding and size assertions (checked against naga's layout in the shader tests).

use bytemuck::{Pod, Zeroable};

/// Most forward offsets per node (the full neighbourhood).
pub const MAX_OFFSETS: usize = 13;
/// Most plate tools a GPU scene may have.
pub const MAX_PLATES: usize = 16;
/// Threads per workgroup of every kernel.
pub const WORKGROUP: u32 = 64;

/// Mirror of WGSL `Plate`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuPlate {
    /// xyz unit normal into the object; w lambda, N/m.
    pub normal_lambda: [f32; 4],
    /// mu, N*s/m.
    pub mu: f32,
    /// The boundary bits that halve its penalty on a node (`Plate::share_bits`).
    pub share_bits: u32,
    /// Coulomb's friction coefficient; [`STICK`] for `"stick"`, negative without friction.
    pub friction: f32,
    /// Padding.
    pub pad: u32,
}

/// The friction coefficient that stands for `"stick"` (finite: WGSL may assume no
/// infinities).
pub const STICK: f32 = 1e30;

/// A model friction as the kernels read it: the coefficient, [`STICK`], or -1 (none).
pub fn friction_coefficient(f: Option<crate::model::Friction>) -> f32 {
    match f {
        None => -1.0,
        Some(f) if f.coefficient.is_finite() => f.coefficient as f32,
        Some(_) => STICK,
    }
}

/// Mirror of WGSL `Params`: the scene's constants, one uniform buffer.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct GpuParams {
    /// px, py, pz points per axis; w node count.
    pub points: [u32; 4],
    /// x slots per node; y plates; z constraints; w kinematics stride (vec4 per step).
    pub counts: [u32; 4],
    /// x gravity on; y floor on; z sample entry count; w health partials base.
    pub flags: [u32; 4],
    /// xyz lattice spacing, m; w the step h, s.
    pub spacing_h: [f32; 4],
    /// t_rate N*s/m, t_ext N/m, x_rate s, x_loss (`LinkCoeffs::x_loss`).
    pub coeffs: [f32; 4],
    /// xyz gravity, m/s^2.
    pub gravity: [f32; 4],
    /// xyz a point on the floor, m; w lambda, N/m.
    pub floor_point: [f32; 4],
    /// xyz floor normal; w mu, N*s/m.
    pub floor_normal: [f32; 4],
    /// x distance and volume tools; y 1 when one is a volume tool; z their first
    /// kinematics vec4 per step; w tool voxels in all.
    pub contact: [u32; 4],
    /// Implicit integrator: on, iteration cap, node workgroups, first kinematics vec4 of
    /// the plates' end-of-step positions.
    pub implicit: [u32; 4],
    /// Implicit integrator: tolerance^2, h times the links' backward-Euler damping (kg),
    /// h^2 (s^2), unused.
    pub implicit_f: [f32; 4],
    /// x 1 with the volume term; y 1 with friction (anchors bound); z planes (plates and
    /// the floor) per node in the anchor buffer; w unused.
    pub cells_on: [u32; 4],
    /// x the floor's friction coefficient (as [`GpuPlate::friction`]); yzw unused.
    pub friction_f: [f32; 4],
    /// Volume term: bulk (Pa), bulk_viscosity (Pa*s), a cell's rest volume V0 (m^3),
    /// `h (bulk_viscosity + h bulk) / V0` (kg/m^4).
    pub volume: [f32; 4],
    /// Per forward offset: grid offset xyz, w node-index difference.
    pub offsets: [[i32; 4]; MAX_OFFSETS],
    /// Per forward offset: rest vector xyz, m; w rest length, m.
    pub offset_rest: [[f32; 4]; MAX_OFFSETS],
    /// Per forward offset: x the boundary bits that halve its links; yzw zero.
    pub offset_bits: [[u32; 4]; MAX_OFFSETS],
    /// x the boundary bits that halve the floor's penalty; yzw zero.
    pub shares: [u32; 4],
    /// The plate tools.
    pub plates: [GpuPlate; MAX_PLATES],
}

const _: () = assert!(std::mem::size_of::<GpuPlate>() == 32);
const _: () = assert!(std::mem::size_of::<GpuParams>() == 15 * 16 + 3 * 13 * 16 + 16 * 32);

/// Words of the contact accumulator buffer before the first tool's header, and per tool
/// header (`CACC_HEADER` in `contact_common.wgsl`).
pub const CACC_HEADER: u32 = 32;

/// vec4s of the contact results buffer per tool (`COUT_STRIDE` in `contact_common.wgsl`).
pub const COUT_STRIDE: usize = 10;

/// The `cout` slot of a contact tool's torque (`COUT_TORQUE` in `contact_common.wgsl`).
pub const COUT_TORQUE: u32 = 9;

/// Sample slots per distance or volume tool: its force and penetration, its point, its
/// torque (`CONTACT_PARTS` in `contact_common.wgsl`).
pub const CONTACT_PARTS: u32 = 3;

/// Most distance and volume tools a GPU scene may have (one workgroup runs them).
pub const MAX_CONTACT_TOOLS: usize = WORKGROUP as usize;

/// Mirror of WGSL `ContactTool` in `contact_common.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuContactTool {
    /// x kind (0 distance, 1 volume); y first voxel; z voxel count; w unused.
    pub info: [u32; 4],
    /// xyz voxel grid size; w first u32 of its node sums in the accumulator buffer.
    pub dims: [u32; 4],
    /// x lambda (N/m or N/m^3); y mu, N*s/m; z voxel edge, m; w voxel volume, m^3.
    pub coeffs: [f32; 4],
    /// xyz half extents of the local bounding box, m.
    pub half: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<GpuContactTool>() == 64);

/// Mirror of WGSL `StepInfo`; the host spaces them by the uniform offset alignment.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuStepInfo {
    /// Index of this step's first vec4 in the kinematics buffer.
    pub kin_base: u32,
    /// Step counter within the submission.
    pub step: u32,
    /// 1 when the advanced link state is stored (0 for a sample taken without a step).
    pub commit: u32,
    /// 1 when the stored link state is already current (after `set_state`).
    pub ext_current: u32,
    /// The fused kernels, read in the first step's slot: the submission's steps.
    pub fused_steps: u32,
    /// 1 when a sampled batch's first links and cells ran before the fused kernel.
    pub fused_links_done: u32,
    /// Padding.
    pub pad: [u32; 2],
}

const _: () = assert!(std::mem::size_of::<GpuStepInfo>() == 32);

/// Mirror of WGSL `Range` in `reduce.wgsl`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, Default)]
pub struct GpuRange {
    /// First contribution.
    pub start: u32,
    /// One past the last.
    pub end: u32,
    /// 0: sum xyz, max w; 1: max of all.
    pub mode: u32,
    /// Padding.
    pub pad: u32,
}

const _: () = assert!(std::mem::size_of::<GpuRange>() == 16);
