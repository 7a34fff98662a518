//! Throughput measurement shared by `rheotouch bench` and the criterion benches.
//!
//! Bench lattices start with small random velocities (1 mm/s), not from rest under
//! gravity: wave fronts spreading from rest leave denormal f32/f64 numbers behind, which
//! slow x86 arithmetic several-fold and would make the numbers meaningless.

pub mod contact;
pub mod copy;
pub mod dispatch;
pub mod implicit;
pub mod pacing;
pub mod solve;

use std::time::Instant;

use crate::cpu::CpuStepper;
use crate::error::Result;
use crate::gpu::{GPU_BYTES_PER_NODE, GPU_BYTES_PER_SLOT, GpuStepper};
use crate::model::lattice::{CPU_BYTES_PER_NODE, CPU_BYTES_PER_SLOT};
use crate::scene::{Neighbourhood, Scene};
use crate::stepper::Stepper;

/// Bytes the CPU's one-pass explicit step (`cpu/kernels/links_nodes.rs`, every unsampled
/// step) must move per link slot: Voigt extension read and the next one written (16).
/// The link forces stay in a per-thread buffer in cache; the two-pass step (sampled
/// steps, and the GPU's layout) also writes them (24) and reads them from both ends (48).
pub const CPU_TRAFFIC_PER_SLOT: f64 = 16.0;
/// Bytes the CPU's one-pass step must move per node: displacement and velocity read (48;
/// the neighbouring pieces' second reads hit the cache) and the next ones written (48),
/// mass and mask (12).
pub const CPU_TRAFFIC_PER_NODE: f64 = 108.0;
/// Bytes the GPU step must move per link slot: Voigt extension read and write (8), force
/// written (16) and read by both ends (32).
pub const GPU_TRAFFIC_PER_SLOT: f64 = 56.0;
/// Bytes the GPU step must move per node: displacement and velocity read by the link
/// kernel (32), read and written by the node kernel (64), mask and constraint (8).
pub const GPU_TRAFFIC_PER_NODE: f64 = 104.0;

/// A free bench lattice of `divisions` in a 0.1 m box (k = 40 N/m, c1 = 0.2, c2 = 30 N*s/m,
/// 1 g per node, h = 10 us).
pub fn bench_scene(divisions: [u64; 3], neighbours: Neighbourhood) -> Result<Scene> {
    let nodes: u64 = divisions.iter().map(|d| d + 1).product();
    let nb = match neighbours {
        Neighbourhood::Axis => "axis",
        Neighbourhood::Face => "face",
        Neighbourhood::Full => "full",
    };
    let toml = format!(
        r#"
        [object]
        size = [0.1, 0.1, 0.1]
        divisions = [{}, {}, {}]
        mass = {}
        neighbours = "{nb}"
        [material]
        k = 40.0
        c1 = 0.2
        c2 = 30.0
        [simulation]
        dt = 1e-5
        duration = 1.0
        memory_budget = 1e12
        "#,
        divisions[0],
        divisions[1],
        divisions[2],
        1e-3 * nodes as f64
    );
    Scene::from_toml_str(&toml, "bench")
}

/// Deterministic random initial velocities (m/s) of amplitude 1 mm/s.
pub fn bench_velocities(nodes: usize) -> Vec<[f64; 3]> {
    let mut seed = 0x2545_F491_4F6C_DD1Du64;
    let mut next = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    (0..nodes)
        .map(|_| [2e-3 * next(), 2e-3 * next(), 2e-3 * next()])
        .collect()
}

/// A CPU stepper on the bench lattice, in its random initial state.
pub fn cpu_bench_stepper(scene: &Scene) -> Result<CpuStepper> {
    let mut st = CpuStepper::new(crate::Model::from_scene(scene)?);
    let n = st.model().lattice.node_count();
    let ext = vec![0.0; st.model().lattice.slot_count()];
    st.set_state(&vec![[0.0; 3]; n], &bench_velocities(n), &ext)?;
    Ok(st)
}

/// A GPU stepper on the bench lattice, in its random initial state.
pub fn gpu_bench_stepper(
    ctx: std::sync::Arc<crate::gpu::GpuContext>,
    scene: &Scene,
) -> Result<GpuStepper> {
    crate::gpu::check_scene(&ctx, scene)?;
    let mut st = GpuStepper::new(ctx, crate::Model::from_scene(scene)?)?;
    let n = st.model().lattice.node_count();
    let ext = vec![0.0; st.model().lattice.slot_count()];
    st.set_state(&vec![[0.0; 3]; n], &bench_velocities(n), &ext)?;
    Ok(st)
}

/// One row of the bench table.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    /// Intervals per axis.
    pub divisions: [u64; 3],
    /// Mass points.
    pub nodes: usize,
    /// Links.
    pub links: usize,
    /// Backend and adapter.
    pub backend: String,
    /// Steps timed.
    pub steps: u64,
    /// Steps per second.
    pub steps_per_s: f64,
    /// Link updates per second.
    pub link_updates_per_s: f64,
    /// Wall time per link update, ns.
    pub ns_per_link: f64,
    /// Memory the backend holds per node, bytes.
    pub bytes_per_node: f64,
    /// Memory the backend holds per link, bytes.
    pub bytes_per_link: f64,
    /// Bytes one step must move (model: per slot and per node traffic).
    pub bytes_per_step: f64,
    /// Achieved bandwidth at that traffic, GB/s.
    pub bandwidth_gb_s: f64,
}

/// Times `stepper` for at least `min_s` seconds (and at least `min_steps` steps) after a
/// warm-up, waiting for the GPU at the end of each timed block.
/// [`Error::Interrupted`](crate::Error::Interrupted) at simulated time `time_s` when a stop was requested (a signal):
/// every timing loop looks between its blocks, so a bench stops within one block.
pub fn check_stop(time_s: f64) -> Result<()> {
    if crate::run::stop_requested() {
        Err(crate::error::Error::Interrupted { time_s })
    } else {
        Ok(())
    }
}

pub fn time_steps(stepper: &mut dyn Stepper, min_steps: u64, min_s: f64) -> Result<(u64, f64)> {
    stepper.advance(min_steps.clamp(1, 20))?;
    stepper.finish()?;
    let start = Instant::now();
    let mut steps = 0u64;
    let mut block = min_steps.max(1);
    loop {
        check_stop(stepper.time_s())?;
        stepper.advance(block)?;
        stepper.finish()?;
        steps += block;
        let t = start.elapsed().as_secs_f64();
        if t >= min_s && steps >= min_steps {
            return Ok((steps, t));
        }
        block = (block * 2).min(1 << 16);
    }
}

/// Builds a [`BenchRow`] from a timing.
pub fn row(scene: &Scene, backend: String, gpu: bool, steps: u64, wall_s: f64) -> BenchRow {
    let o = &scene.object;
    let (nodes, links, slots) = crate::model::lattice::counts(o.divisions, o.neighbours);
    let (per_node, per_slot, t_node, t_slot) = if gpu {
        (
            GPU_BYTES_PER_NODE as f64,
            GPU_BYTES_PER_SLOT as f64,
            GPU_TRAFFIC_PER_NODE,
            GPU_TRAFFIC_PER_SLOT,
        )
    } else {
        (
            CPU_BYTES_PER_NODE,
            CPU_BYTES_PER_SLOT,
            CPU_TRAFFIC_PER_NODE,
            CPU_TRAFFIC_PER_SLOT,
        )
    };
    let sps = steps as f64 / wall_s;
    let links_f = links.max(1) as f64;
    let bytes_step = t_node * nodes as f64 + t_slot * slots as f64;
    BenchRow {
        divisions: o.divisions,
        nodes: nodes as usize,
        links: links as usize,
        backend,
        steps,
        steps_per_s: sps,
        link_updates_per_s: sps * links as f64,
        ns_per_link: 1e9 / (sps * links_f),
        bytes_per_node: per_node,
        bytes_per_link: per_slot * slots as f64 / links_f,
        bytes_per_step: bytes_step,
        bandwidth_gb_s: bytes_step * sps / 1e9,
    }
}

/// One line naming this machine for a benchmark's output: the processor (its model name,
/// family and model from `/proc/cpuinfo` where there is one) and the threads it offers,
/// e.g. `machine: AMD EPYC (family 26, model 2), 2 CPU threads`.
pub fn machine_line() -> String {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |key: &str| {
        info.lines()
            .find(|l| l.split(':').next().is_some_and(|k| k.trim() == key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let cpu = match (field("model name"), field("cpu family"), field("model")) {
        (Some(name), Some(family), Some(model)) => {
            format!("{name} (family {family}, model {model})")
        }
        (Some(name), _, _) => name,
        _ => std::env::consts::ARCH.to_string(),
    };
    format!("machine: {cpu}, {threads} CPU threads")
}
