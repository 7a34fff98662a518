//! The CPU reference stepper: f64, multi-threaded with rayon, deterministic.
//!
//! One step from `t_n` to `t_n + h` runs the same kernels, in the same order, as the GPU
//! path (`shaders/`):
//!
//! 1. [`kernels::links`] (`links.wgsl`): per link slot, the length rate `dl/dt` from the end
//!    velocities (symplectic Euler's velocities: those of the step that ended at `t_n`),
//!    the exact update of the Voigt extension over that step (equation 3, in place), and
//!    the tension at `t_n`, stored as the force on end `a`.
//! 2. On a sampled step, [`kernels::reduce`] (`sample_nodes.wgsl`, `health.wgsl`,
//!    `reduce.wgsl`): tool forces, constraint reactions and health at `t_n`.
//! 3. [`kernels::nodes`] (`nodes.wgsl`): per node, gather the incident links (per offset, the
//!    forward link minus the backward one), add contact on surface nodes and gravity,
//!    then symplectic Euler `v += h F / m; u += h v`; then constrained nodes take their
//!    prescribed state for `t_n + h`.
//!
//! With `integrator = "implicit"`, kernel 3 is replaced by the backward-Euler solve of
//! `kernels::implicit_*` and `kernels::cg` (predicted link forces, conjugate gradients, update), the same kernels as
//! the GPU's `implicit_*` and `cg_*`.
//!
//! Where nothing else reads a pass's output the CPU folds passes the GPU keeps apart
//! ([`CpuStepper::set_one_pass`]): an unsampled explicit step runs kernels 1 and 3 in one
//! pass per piece of nodes (`kernels/links_nodes.rs`: the same bits, a third of the
//! bytes), and an implicit step without constraints advances the Voigt extensions inside
//! `implicit_links` instead of kernel 1 (the same to rounding).
//!
//! Layout (structure of arrays, for SIMD): displacements and velocities are one plane per
//! component; link state is one plane per forward offset `o` (node-major within it), with
//! `pad` zeros in front so that backward reads never leave the plane. Slots without a link
//! keep a zero force forever, so the gather needs no masks. Every sum has a fixed order, so
//! the result is bit-identical whatever the thread count. Nodes store their displacement
//! from the rest position, as the f32 GPU path does.
//!
//! Rooms: this file holds the stepper's state ([`CpuStepper`] and the contact tools'
//! state); `stepper.rs` its life cycle and the [`Stepper`](crate::Stepper) implementation; [`kernels`] one
//! file per WGSL kernel, named as in `shaders/` (the CPU twins, read side by side).

pub mod kernels;
mod simd;
mod stepper;

pub use kernels::implicit_common::SolveStats;

use std::collections::VecDeque;

use glam::DVec3;

use crate::contact::{ContactResult, ToolPose};
use crate::model::Model;
use crate::stepper::{HealthLimits, Sample, ToolState};
use kernels::contact_common::NodeField;
use kernels::contact_force::{DistanceProxy, VolumeState};

type Vec3 = [f64; 3];

/// Nodes per work item of the node kernel (and rows are grouped to about this many
/// slots per work item in the link kernel).
const CHUNK: usize = 1024;
/// Lattices with fewer link slots than this run on the calling thread: below it rayon's
/// fork-join costs more than it saves.
const PAR_MIN: usize = 16384;

/// Three planes of f64, one per component.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Planes3 {
    pub(crate) x: Vec<f64>,
    pub(crate) y: Vec<f64>,
    pub(crate) z: Vec<f64>,
}

impl Planes3 {
    pub(crate) fn zeros(n: usize) -> Self {
        Planes3 {
            x: vec![0.0; n],
            y: vec![0.0; n],
            z: vec![0.0; n],
        }
    }

    #[inline]
    pub(crate) fn get(&self, i: usize) -> Vec3 {
        [self.x[i], self.y[i], self.z[i]]
    }

    /// The three components of elements `i..i + len`.
    #[inline]
    pub(crate) fn run(&self, i: usize, len: usize) -> [&[f64]; 3] {
        [
            &self.x[i..i + len],
            &self.y[i..i + len],
            &self.z[i..i + len],
        ]
    }

    #[inline]
    pub(crate) fn set(&mut self, i: usize, v: Vec3) {
        self.x[i] = v[0];
        self.y[i] = v[1];
        self.z[i] = v[2];
    }
}

/// The CPU reference stepper.
#[derive(Debug, Clone)]
pub struct CpuStepper {
    model: Model,
    /// Displacement of each node from its rest position, m.
    disp: Planes3,
    /// Velocity of each node, m/s.
    vel: Planes3,
    /// Voigt extension `l_v - L` per link slot, m; plane `o` starts at `o * stride`.
    ext: Vec<f64>,
    /// Force of each link slot on its end `a`, N (end `b` gets the opposite); same layout.
    force: Planes3,
    /// Distance between link planes: `pad + nodes + pad`.
    stride: usize,
    /// Zero slots on each side of a plane: the largest offset's node-index difference
    /// (positive or negative), so that backward reads stay inside the plane.
    pad: usize,
    /// Per offset, the nodes inside its run whose slot holds no link.
    not_links: Vec<Vec<u32>>,
    /// Node mass, kg.
    mass_kg: Vec<f64>,
    /// Plate positions (m) and velocities (m/s) at the current time.
    tool_pos_m: Vec<Vec3>,
    tool_vel_m_s: Vec<Vec3>,
    /// Externally set poses, in scene tool order.
    tool_override: Vec<Option<ToolState>>,
    /// Distance and volume tools' state.
    contact: CpuContact,
    step: u64,
    /// Link forces hold the forces at the current time.
    forces_current: bool,
    /// The stored Voigt extensions are those of the current time already (after a sample
    /// without a step, or `set_state`), not of the previous step.
    ext_current: bool,
    latest: Option<Sample>,
    pending: VecDeque<Sample>,
    limits: HealthLimits,
    /// The implicit integrator's work space (`None` with the symplectic one).
    implicit: Option<kernels::implicit_common::Implicit>,
    /// Friction anchors per node per plane (plates, then the floor; empty without
    /// friction): see [`kernels::common::plane_friction`].
    anchors: Vec<kernels::common::Anchor>,
    /// Per cell corner `(dV/dx_k m^2, p Pa)` of the volume term (empty without one).
    cells: Vec<kernels::cells::CellCorner>,
    /// The next state a one-pass explicit step writes ([`kernels::links_nodes`]).
    next: kernels::links_nodes::NextState,
    /// Unsampled explicit steps run as one pass (the default; see
    /// [`CpuStepper::set_one_pass`]).
    one_pass: bool,
    /// Nodes per piece of the one-pass step (`None`: [`kernels::links_nodes::piece_len`]'s
    /// choice; tests set others).
    one_pass_piece: Option<usize>,
    /// The implicit link pass brings the Voigt extensions up to date this step (instead of
    /// the link kernel: implicit scenes without constraints, whose link forces nothing
    /// reads).
    implicit_advance: bool,
}

/// The deformed lattice as the contact code sees it.
pub(crate) struct CpuField<'a> {
    /// Rest positions, m.
    pub(crate) rest: &'a [Vec3],
    /// Displacements, m.
    pub(crate) disp: &'a Planes3,
    /// Velocities, m/s.
    pub(crate) vel: &'a Planes3,
}

impl NodeField for CpuField<'_> {
    #[inline]
    fn pos(&self, i: usize) -> DVec3 {
        DVec3::from_array(self.rest[i]) + DVec3::from_array(self.disp.get(i))
    }

    #[inline]
    fn vel(&self, i: usize) -> DVec3 {
        DVec3::from_array(self.vel.get(i))
    }
}

/// State of the distance and volume tools on the CPU.
#[derive(Debug, Clone)]
struct CpuContact {
    /// Pose of each contact tool at the current time.
    poses: Vec<ToolPose>,
    /// Each contact tool's velocity over the coming step (the chord to its pose at the
    /// step's end), m/s: the implicit system's prediction of its depth (implicit only).
    next_vel: Vec<DVec3>,
    proxies: Vec<DistanceProxy>,
    vstates: Vec<VolumeState>,
    results: Vec<ContactResult>,
    /// Contact force on each node from these tools, N (dense; zero but where touched).
    extra: Planes3,
    extra_touched: Vec<u32>,
    /// Per node, the sum of the current volume tool's voxel weights.
    node_w: Vec<f64>,
    /// The tools' normal penalties linearised on the nodes they push (the implicit
    /// system's terms; filled for the implicit integrator only).
    terms: Vec<kernels::contact_force::ToolTerm>,
    touched: Vec<u32>,
    /// A box holding every node after the last step, m: the volume tools skip voxels
    /// outside it (grown by half a voxel) without a walk.
    object_bounds: Bounds,
    /// Each constraint's nodes' box at rest, m (moved by its prescribed displacement).
    constraint_rest: Vec<Bounds>,
}

/// An axis-aligned box, m (empty: `lo = +inf`, `hi = -inf`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bounds {
    /// Minimum corner, m.
    pub(crate) lo: Vec3,
    /// Maximum corner, m.
    pub(crate) hi: Vec3,
}

impl Bounds {
    /// The box holding nothing.
    pub(crate) const EMPTY: Bounds = Bounds {
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
    };

    /// Grows the box to hold `p` (m).
    #[inline]
    pub(crate) fn add(&mut self, p: Vec3) {
        *self = self.union(Bounds { lo: p, hi: p });
    }

    /// The box holding both.
    pub(crate) fn union(mut self, o: Bounds) -> Bounds {
        for a in 0..3 {
            self.lo[a] = self.lo[a].min(o.lo[a]);
            self.hi[a] = self.hi[a].max(o.hi[a]);
        }
        self
    }

    /// The box of `points` (m).
    pub(crate) fn of(points: impl Iterator<Item = Vec3>) -> Bounds {
        let mut b = Bounds::EMPTY;
        points.for_each(|p| b.add(p));
        b
    }
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Runs `f` with this thread's work buffer of `len` elements (kept and grown between calls:
/// no allocation per step), for a kernel's per-thread scratch (the implicit product's, the
/// one-pass step's). Not reentrant: `f` must not call it again.
pub(crate) fn with_scratch<R>(len: usize, f: impl FnOnce(&mut [f64]) -> R) -> R {
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        if s.len() < len {
            s.resize(len, 0.0);
        }
        f(&mut s[..len])
    })
}

/// `a + b`.
#[inline]
pub(crate) fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
