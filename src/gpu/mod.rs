//! The GPU path: WGSL compute kernels through wgpu, f32, cross-checked against the CPU
//! reference path.
//!
//! Rooms: [`context`] finds an adapter (honouring `WGPU_BACKEND` and `WGPU_ADAPTER_NAME`)
//! and opens a device; [`shaders`] holds the WGSL sources and [`bindings`] reads their
//! bind-group layouts by naga reflection; [`pipelines`] holds the stateless compute
//! pipelines (one [`pipelines::ComputeKernel`] per kernel), built once per device;
//! [`state`] holds one scene's buffers and bind groups; [`readback`] the staging ring;
//! [`limits`] checks a scene against the adapter before anything is allocated;
//! [`stepper`] ties them to the [`crate::Stepper`] interface. [`layout`] has the host
//! mirrors of the WGSL structs.

pub mod bindings;
mod buffer;
mod cg_state;
pub mod context;
pub mod fused;
pub mod layout;
pub mod limits;
pub mod pipelines;
pub mod readback;
pub mod shaders;
pub mod state;
pub mod stepper;

pub use buffer::GpuBuffer;
pub use context::GpuContext;
pub use limits::{check_fits, check_scene};
pub use pipelines::GpuPipelines;
pub use state::GpuState;
pub use stepper::{
    GPU_BYTES_PER_NODE, GPU_BYTES_PER_SLOT, GpuStepper, MAX_BATCH, SolverIterations,
};

/// A stepper's state on a GPU device, for a consumer on the same device (the renderer
/// reads the displacements in place instead of a copy through the host).
pub trait GpuResident {
    /// The device, and the node displacement buffer on it (per node xyz m, w inverse
    /// mass 1/kg, `vec4<f32>`).
    fn displacement_buffer(&self) -> (std::sync::Arc<GpuContext>, wgpu::Buffer);
}
