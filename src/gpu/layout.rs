//! `#[repr(C)]` host mirrors of the WGSL structs in `shaders/common.wgsl`, with explicit
//! padding and size assertions (checked against naga's layout in the shader tests).

use bytemuck::{Pod, Zeroable};

/// Most forward offsets per node (the full neighbourhood).
pub const MAX_OFFSETS: usize = 13;
/// Most plate tools a GPU scene may have.
pub const MAX_PLATES: usize = 16;
/// Threads per workgroup of every kernel.
pub const WORKGROUP: u32 = 64;

/// A `#[repr(C)]` `Pod` host mirror of a WGSL struct: the struct, and its fields' names and
/// byte offsets ([`WgslMirror::FIELDS`]), which the shader tests compare with naga's layout
/// of the WGSL struct of the same field names. Adding a field means adding it here and in
/// the WGSL struct, nothing else.
macro_rules! wgsl_mirror {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $($(#[$fmeta:meta])* pub $field:ident : $ty:ty,)*
        }
    ) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Pod, Zeroable)]
        pub struct $name {
            $($(#[$fmeta])* pub $field: $ty,)*
        }

        impl WgslMirror for $name {
            const FIELDS: &'static [(&'static str, usize)] =
                &[$((stringify!($field), std::mem::offset_of!($name, $field)),)*];
        }
    };
}

/// A host struct that mirrors a WGSL struct field by field.
pub trait WgslMirror: Pod {
    /// Each field's name (the WGSL member's) and byte offset, in order.
    const FIELDS: &'static [(&'static str, usize)];
}

wgsl_mirror! {
    /// Mirror of WGSL `Plate`.
    #[derive(Default)]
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

wgsl_mirror! {
    /// Mirror of WGSL `LinkCoeffs`: the link law over one step (`LinkCoeffs` of the model,
    /// in f32).
    #[derive(Default)]
    pub struct GpuLinkCoeffs {
        /// Tension per unit of length rate, N*s/m.
        pub t_rate: f32,
        /// Tension per unit of Voigt extension, N/m.
        pub t_ext: f32,
        /// Voigt extension gained per unit of length rate over the step, s.
        pub x_rate: f32,
        /// Fraction of the Voigt extension relaxed over the step (`LinkCoeffs::x_loss`).
        pub x_loss: f32,
    }
}

wgsl_mirror! {
    /// Mirror of WGSL `Params`: the scene's constants, one uniform buffer (each field's
    /// meaning is documented on the WGSL side, `shaders/common.wgsl`).
    pub struct GpuParams {
        /// Points per axis.
        pub points: [u32; 3],
        /// Node count.
        pub node_count: u32,
        /// Lattice spacing per axis, m.
        pub spacing_m: [f32; 3],
        /// The integrator's step h, s.
        pub h_s: f32,
        /// Gravity, m/s^2 (zero when off).
        pub gravity_m_s2: [f32; 3],
        /// The floor's friction coefficient (as [`GpuPlate::friction`]).
        pub floor_friction: f32,
        /// A point on the floor, m.
        pub floor_point_m: [f32; 3],
        /// The floor's lambda, N/m.
        pub floor_lambda_n_m: f32,
        /// The floor's unit normal.
        pub floor_normal: [f32; 3],
        /// The floor's mu, N*s/m.
        pub floor_mu_n_s_m: f32,
        /// The link law over one step.
        pub link: GpuLinkCoeffs,
        /// Link slots per node.
        pub slots_per_node: u32,
        /// Plate tools.
        pub plate_count: u32,
        /// Constraints.
        pub constraint_count: u32,
        /// vec4s of the kinematics buffer per step.
        pub kin_stride: u32,
        /// 1 with gravity.
        pub gravity_on: u32,
        /// 1 with a floor.
        pub floor_on: u32,
        /// Sample entries.
        pub sample_entries: u32,
        /// The first health partial in the sample buffer.
        pub health_base: u32,
        /// Distance and volume tools.
        pub contact_tools: u32,
        /// 1 when one of them is a volume tool.
        pub any_volume_tool: u32,
        /// Their first kinematics vec4 in a step.
        pub contact_kin_base: u32,
        /// Tool voxels in all.
        pub tool_voxels: u32,
        /// Implicit integrator: 1 when on.
        pub implicit_on: u32,
        /// Implicit integrator: conjugate-gradient iterations per step at most.
        pub max_iterations: u32,
        /// Implicit integrator: node workgroups (one partial sum each).
        pub node_groups: u32,
        /// Implicit integrator: the first kinematics vec4 of the plates' end-of-step
        /// positions.
        pub plates_end_kin_base: u32,
        /// Implicit integrator: the tolerance squared, dimensionless.
        pub tolerance_sq: f32,
        /// Implicit integrator: h times the links' backward-Euler damping, kg.
        pub h_damping_kg: f32,
        /// Implicit integrator: h^2, s^2.
        pub h_sq_s2: f32,
        /// The boundary bits that halve the floor's penalty on a node.
        pub floor_share_bits: u32,
        /// 1 with the volume term.
        pub volume_on: u32,
        /// 1 with friction (anchors bound).
        pub friction_on: u32,
        /// Planes (plates and the floor) per node in the anchor buffer.
        pub anchor_planes: u32,
        /// Padding.
        pub pad0: u32,
        /// Volume term: bulk modulus, Pa.
        pub bulk_pa: f32,
        /// Volume term: bulk viscosity, Pa*s.
        pub bulk_viscosity_pa_s: f32,
        /// Volume term: a cell's rest volume V0, m^3.
        pub cell_rest_volume_m3: f32,
        /// Volume term: `h (bulk_viscosity + h bulk) / V0`, kg/m^4.
        pub volume_coeff_kg_m4: f32,
        /// Per forward offset: grid offset xyz, w node-index difference.
        pub offsets: [[i32; 4]; MAX_OFFSETS],
        /// Per forward offset: rest vector xyz, m; w rest length, m.
        pub offset_rest: [[f32; 4]; MAX_OFFSETS],
        /// Per forward offset: x the boundary bits that halve its links; yzw zero.
        pub offset_bits: [[u32; 4]; MAX_OFFSETS],
        /// The plate tools.
        pub plates: [GpuPlate; MAX_PLATES],
    }
}

const _: () = assert!(std::mem::size_of::<GpuPlate>() == 32);
const _: () = assert!(std::mem::size_of::<GpuParams>() == 13 * 16 + 3 * 13 * 16 + 16 * 32);

/// Words of the contact accumulator buffer before the first tool's header, and per tool
/// header (`CACC_HEADER` in `contact_common.wgsl`).
pub const CACC_HEADER: u32 = 32;

/// vec4s of the contact results buffer per tool (`COUT_STRIDE` in `contact_common.wgsl`).
pub const COUT_STRIDE: usize = 12;

/// The `cout` slot of a contact tool's torque (`COUT_TORQUE` in `contact_common.wgsl`).
pub const COUT_TORQUE: u32 = 9;

/// Sample slots per distance or volume tool: its force and penetration, its point, its
/// torque (`CONTACT_PARTS` in `contact_common.wgsl`).
pub const CONTACT_PARTS: u32 = 3;

/// Most distance and volume tools a GPU scene may have (one workgroup runs them).
pub const MAX_CONTACT_TOOLS: usize = WORKGROUP as usize;

wgsl_mirror! {
    /// Mirror of WGSL `ContactTool` in `contact_common.wgsl`.
    #[derive(Default)]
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
}

const _: () = assert!(std::mem::size_of::<GpuContactTool>() == 64);

wgsl_mirror! {
    /// Mirror of WGSL `StepInfo`; the host spaces them by the uniform offset alignment.
    #[derive(Default)]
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
        pub pad0: u32,
        /// Padding.
        pub pad1: u32,
    }
}

const _: () = assert!(std::mem::size_of::<GpuStepInfo>() == 32);

wgsl_mirror! {
    /// Mirror of WGSL `Range` in `reduce.wgsl`.
    #[derive(Default)]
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
}

const _: () = assert!(std::mem::size_of::<GpuRange>() == 16);
