//! The CPU twins of the WGSL kernels: `<stem>.rs` here does in f64 what
//! `shaders/<stem>.wgsl` does in f32, function for function under the same names (the
//! small kernels of the conjugate-gradient solve, `shaders/cg/`, share `cg.rs`; the
//! `*_common.wgsl` files have `*_common.rs` twins). `tests/shaders.rs` fails when a kernel
//! has no twin or a twin lacks one of its shader's functions.
//!
//! Each file adds its kernel to [`crate::cpu::CpuStepper`] as a method (or holds its free
//! functions), so a step reads as the GPU's dispatch order: `links`, `cells` (scenes with a volume
//! term), `voxel_overlap` and `contact_force`, on a sampled step `sample_nodes`, `health` and `reduce`, then `nodes`
//! (or `implicit_links`, `implicit_rhs`, `cg`, `implicit_finish`). `links_nodes.rs` is no
//! shader's twin: it runs `links` and `nodes` in one pass on unsampled explicit steps.

pub mod cells;
pub mod cg;
pub(crate) mod cg_planes;
pub(crate) mod cg_vectors;
pub mod common;
pub mod contact_common;
pub mod contact_force;
pub mod fused;
pub mod fused_implicit;
pub mod health;
pub mod implicit_common;
pub mod implicit_finish;
pub mod implicit_links;
pub mod implicit_rhs;
pub mod links;
pub(crate) mod links_nodes;
pub mod nodes;
pub mod reduce;
pub mod sample_nodes;
pub mod voxel_overlap;
