//! When a batch of steps runs as one dispatch of a fused kernel (`shaders/fused.wgsl`,
//! `shaders/fused_implicit.wgsl`) instead of one dispatch per phase per step.
//!
//! A fused kernel is one workgroup looping over the batch's steps with storage barriers
//! between the phases, calling the per-phase kernels' own functions over the workgroups
//! they would have had, so its results are theirs. It pays off where dispatch latency, not
//! the work, sets a step's time: small lattices. One workgroup does all the work, so past
//! some size the per-phase kernels (the whole GPU) win again. Where that size lies depends
//! on the adapter:
//!
//! - A software adapter (lavapipe) runs a workgroup on one CPU thread and the per-phase
//!   kernels' workgroups on all of them, at 30-60 us per dispatch. Measured here
//!   (`bench --dispatch`, docs/gpu.md): the explicit per-phase kernels are 2.6x faster
//!   than the fused one on the default lattice (which loses the second thread); the
//!   implicit fused kernel is 1.5x faster than its 510 dispatches per step. Lavapipe also
//!   ends every loop of a shader invocation once it has run [`SOFTWARE_LOOP_LIMIT`] loop
//!   iterations in all (gallivm's loop limiter, against runaway shaders): a fused
//!   dispatch past that silently stops stepping (found by `tests/gpu_fused.rs`: the
//!   default lattice's implicit batches went wrong from their 15th step). So on a
//!   software adapter only the implicit integrator is fused, in batches of at most
//!   [`software_max_steps`] steps, and only where one step at the solver's iteration cap
//!   fits (the default lattice: one step per dispatch; 20 x 10 x 14: not fused).
//! - On a GPU, one workgroup runs on one compute unit: a phase costs about one memory
//!   round trip per [`FUSED_THREADS`] (explicit) or 64 (implicit) elements, against a few
//!   microseconds per dispatch. The explicit kernel is fused up to [`GPU_EXPLICIT_PASSES`]
//!   workgroup passes per step; the implicit one, whose per-phase path records every
//!   iteration up to the cap (gated ones launch no workgroups after convergence, but
//!   each is still a recorded dispatch), while the node count fits
//!   [`GPU_IMPLICIT_NODE_GROUPS`] workgroups.
//!   These are estimates from that reasoning, not measurements on a real GPU;
//!   `scripts/gpu-report.sh` measures both paths on the default scene. A GPU's watchdog
//!   (Windows resets a device whose work runs past 2 s) bounds a dispatch too: a fused
//!   batch on a GPU is cut to [`GPU_LOOP_BUDGET`] loop iterations per invocation at its
//!   worst case (every step at the solver's iteration cap; a loop iteration costs about
//!   one memory round trip, 0.5-1 us, so 50-100 ms), see [`fused_batch`].
//!
//! `RHEOTOUCH_GPU_FUSED=on|off|auto` overrides the choice (benchmarks, parity tests).
//! Scenes with distance or volume tools always use the per-phase kernels.

use crate::error::{Error, Result};
use crate::model::Model;

/// Threads of the explicit fused kernel's workgroup (`FUSED_WG` in `fused.wgsl`); the
/// implicit one has the per-phase kernels' [`super::layout::WORKGROUP`].
pub const FUSED_THREADS: u32 = 256;
/// Loop iterations a lavapipe shader invocation runs in all before every loop is ended
/// (gallivm's `LP_MAX_TGSI_LOOP_ITERATIONS`).
pub const SOFTWARE_LOOP_LIMIT: u64 = 65_535;
/// On a GPU, the explicit kernel is fused while a step takes at most this many workgroup
/// passes (link slots and nodes over [`FUSED_THREADS`]).
pub const GPU_EXPLICIT_PASSES: usize = 8;
/// On a GPU, the implicit kernel is fused while the nodes fill at most this many
/// workgroups of 64.
pub const GPU_IMPLICIT_NODE_GROUPS: usize = 64;
/// Loop iterations per invocation a fused dispatch on a GPU may take at its worst case
/// (against the operating system's GPU watchdog; see the module docs).
pub const GPU_LOOP_BUDGET: u64 = 100_000;

/// What `RHEOTOUCH_GPU_FUSED` asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FusedMode {
    /// Fused where this module's rule expects it to be faster.
    Auto,
    /// Fused wherever the scene allows it (an error where it does not).
    On,
    /// Never fused.
    Off,
}

impl FusedMode {
    /// The mode `RHEOTOUCH_GPU_FUSED` names (`auto` when unset or empty).
    pub fn from_env() -> Result<FusedMode> {
        match std::env::var("RHEOTOUCH_GPU_FUSED") {
            Err(_) => Ok(FusedMode::Auto),
            Ok(v) => FusedMode::parse(&v),
        }
    }

    /// `auto`, `on` or `off` (case-insensitive; empty is `auto`).
    pub fn parse(v: &str) -> Result<FusedMode> {
        match v.trim().to_ascii_lowercase().as_str() {
            "" | "auto" => Ok(FusedMode::Auto),
            "on" | "1" | "true" => Ok(FusedMode::On),
            "off" | "0" | "false" => Ok(FusedMode::Off),
            other => Err(Error::Gpu(format!(
                "RHEOTOUCH_GPU_FUSED={other}: takes auto, on or off"
            ))),
        }
    }
}

/// Whether `model`'s batches run fused on an adapter of `device_type` with `limits`.
pub fn choose(
    mode: FusedMode,
    model: &Model,
    device_type: wgpu::DeviceType,
    limits: &wgpu::Limits,
) -> Result<bool> {
    let refuse = |why: String| -> Result<bool> {
        match mode {
            FusedMode::On => Err(Error::Gpu(format!(
                "RHEOTOUCH_GPU_FUSED=on: the fused kernels {why}"
            ))),
            _ => Ok(false),
        }
    };
    if mode == FusedMode::Off {
        return Ok(false);
    }
    if !model.contact_tools.is_empty() {
        return refuse(format!(
            "take no distance or volume tools (the scene has {})",
            model.contact_tools.len()
        ));
    }
    if limits.max_compute_invocations_per_workgroup < FUSED_THREADS
        || limits.max_compute_workgroup_size_x < FUSED_THREADS
    {
        return refuse(format!(
            "need workgroups of {FUSED_THREADS} threads (the adapter allows {})",
            limits
                .max_compute_invocations_per_workgroup
                .min(limits.max_compute_workgroup_size_x)
        ));
    }
    let nodes = model.lattice.node_count();
    let software = device_type == wgpu::DeviceType::Cpu;
    if software && software_max_steps(model) == 0 {
        return refuse(format!(
            "would pass lavapipe's {SOFTWARE_LOOP_LIMIT} loop iterations per invocation in \
             one step (about {} at the solver's iteration cap)",
            loops_per_step(model)
        ));
    }
    if mode == FusedMode::On {
        return Ok(true);
    }
    if software {
        return Ok(model.integrator.is_implicit());
    }
    if model.integrator.is_implicit() {
        return Ok(nodes.div_ceil(64) <= GPU_IMPLICIT_NODE_GROUPS);
    }
    let threads = FUSED_THREADS as usize;
    let passes = model.lattice.slot_count().div_ceil(threads) + nodes.div_ceil(threads);
    Ok(passes <= GPU_EXPLICIT_PASSES)
}

/// An upper bound on the loop iterations one invocation of the fused kernel runs per
/// step (every loop of the functions it calls, the implicit solve at its iteration cap).
pub fn loops_per_step(model: &Model) -> u64 {
    let lat = &model.lattice;
    let n = lat.node_count() as u64;
    let nf = lat.slots_per_node() as u64;
    let planes = model.plane_count() as u64;
    let cells = model.volume.is_some() as u64;
    let wg = 64u64;
    let sg = (n * nf).div_ceil(wg);
    let ng = n.div_ceil(wg);
    let nc = if cells == 1 {
        let c = lat.divisions;
        (c[0] * c[1] * c[2]).div_ceil(wg)
    } else {
        0
    };
    // Per node: the gather over the slots, the planes (twice with friction), the cells'
    // corners (8 cells of 8 corners where the system applies them).
    let node = nf + 2 * planes + 8 * cells;
    if !model.integrator.is_implicit() {
        let lanes = (FUSED_THREADS as u64) / wg;
        return 1 + sg.div_ceil(lanes) + nc.div_ceil(lanes) * 9 + ng.div_ceil(lanes) * (1 + node);
    }
    let sum = 7; // a workgroup sum's tree, and its loop
    let partials = ng.div_ceil(wg) + sum;
    let matvec = ng * (1 + nf + planes + 1 + 64 * cells + sum);
    let iteration = 1 + matvec + ng * (1 + sum) + ng + 2 * partials;
    let iterations = model.integrator.max_iterations as u64 + 1;
    let outside = 1
        + 2 * sg
        + nc * 9
        + ng * (1 + node + 8 * 8 * cells + sum)
        + ng * (1 + sum)
        + partials
        + ng;
    iterations * iteration + outside
}

/// Steps one fused dispatch may take on a software adapter: half of
/// [`SOFTWARE_LOOP_LIMIT`] over [`loops_per_step`] (0: not even one).
pub fn software_max_steps(model: &Model) -> usize {
    ((SOFTWARE_LOOP_LIMIT / 2) / loops_per_step(model).max(1)) as usize
}

/// Steps per submission for the fused kernels: `batch`, cut to [`software_max_steps`]
/// on a software adapter and to [`GPU_LOOP_BUDGET`] over [`loops_per_step`] on a GPU (at
/// least one step).
pub fn fused_batch(model: &Model, device_type: wgpu::DeviceType, batch: usize) -> usize {
    let most = if device_type == wgpu::DeviceType::Cpu {
        software_max_steps(model)
    } else {
        (GPU_LOOP_BUDGET / loops_per_step(model).max(1)) as usize
    };
    batch.min(most).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model(integrator: &str, refine: f64) -> Model {
        let mut scene = crate::sweep::refine(&crate::Scene::default_scene(), refine).unwrap();
        if integrator == "implicit" {
            scene.simulation.integrator = crate::scene::IntegratorKind::Implicit;
            scene.simulation.dt = 1e-3;
        }
        Model::from_scene(&scene).unwrap()
    }

    #[test]
    fn the_rule_fuses_where_dispatches_cost_more_than_the_work() {
        let limits = wgpu::Limits::default();
        let cpu = wgpu::DeviceType::Cpu;
        let gpu = wgpu::DeviceType::DiscreteGpu;
        let auto = |m: &Model, t| choose(FusedMode::Auto, m, t, &limits).unwrap();
        let (sym, imp) = (model("symplectic", 1.0), model("implicit", 1.0));
        // Lavapipe: the implicit integrator only (measured), where a step at the
        // iteration cap stays under half the loop limit.
        assert!(!auto(&sym, cpu));
        assert!(auto(&imp, cpu));
        assert_eq!(software_max_steps(&imp), 1);
        let fine = model("implicit", 2.0);
        assert!(!auto(&fine, cpu));
        let e = choose(FusedMode::On, &fine, cpu, &limits).unwrap_err();
        assert!(e.to_string().contains("loop iterations"), "{e}");
        // Explicit batches of the default lattice: 100 loop iterations a step at most.
        assert!(loops_per_step(&sym) <= 100, "{}", loops_per_step(&sym));
        // A GPU: the default lattice's 6 864 link slots are 27 passes of 256, more than
        // 8; its 528 nodes are 9 workgroups of 64 for the implicit kernel.
        assert!(!auto(&sym, gpu));
        assert!(auto(&imp, gpu));
        let tiny = {
            let mut s = crate::Scene::default_scene();
            s.object.divisions = [2, 1, 1];
            Model::from_scene(&s).unwrap()
        };
        assert!(auto(&tiny, gpu));
        // The watchdog's bound on a GPU: the default lattice's implicit batches at 3
        // steps (each at most about 30 000 loop iterations), explicit ones whole.
        assert_eq!(fused_batch(&imp, gpu, 32), 3);
        assert_eq!(fused_batch(&sym, gpu, 512), 512);
        assert_eq!(fused_batch(&model("implicit", 2.0), gpu, 32), 1);
        // Off never, on wherever the scene allows.
        assert!(!choose(FusedMode::Off, &imp, gpu, &limits).unwrap());
        assert!(choose(FusedMode::On, &sym, cpu, &limits).unwrap());
    }
}
