//! The WGSL sources, one file per kernel (the conjugate-gradient solve's small kernels in
//! `shaders/cg/`), each appended to `common.wgsl`.

/// Structs, bindings and functions shared by the lattice kernels.
pub const COMMON: &str = include_str!("../../shaders/common.wgsl");
/// Contact bindings and geometry, appended to [`COMMON`] for the lattice kernels.
pub const CONTACT_COMMON: &str = include_str!("../../shaders/contact_common.wgsl");
/// The implicit integrator's bindings and helpers, appended for its kernels.
pub const IMPLICIT_COMMON: &str = include_str!("../../shaders/implicit_common.wgsl");

/// A compute kernel's source.
#[derive(Debug, Clone, Copy)]
pub struct Kernel {
    /// Name (the physics phase it implements; the file stem).
    pub name: &'static str,
    /// Its file under `shaders/`, e.g. `links.wgsl` or `cg/cg_alpha.wgsl`.
    pub path: &'static str,
    /// The kernel file's text.
    pub source: &'static str,
    /// Whether it is appended to `common.wgsl` and `contact_common.wgsl`.
    pub uses_common: bool,
    /// Whether `implicit_common.wgsl` comes before it too (the implicit integrator's
    /// kernels, bound with the solver's group 2).
    pub implicit: bool,
    /// A fused kernel's phases: their files come before its own, which has its `main`
    /// (empty for the per-phase kernels, whose files hold `fn <name>_kernel(wid, nwg,
    /// lid)` and get an entry point that sets the step info and calls it).
    pub parts: &'static [Kernel],
}

impl Kernel {
    /// The complete WGSL module text.
    pub fn module_source(&self) -> String {
        if !self.uses_common {
            return self.source.to_string();
        }
        let mut src = format!("{COMMON}\n{CONTACT_COMMON}\n");
        if self.implicit {
            src.push_str(IMPLICIT_COMMON);
            src.push('\n');
        }
        for p in self.parts {
            src.push_str(p.source);
            src.push('\n');
        }
        src.push_str(self.source);
        if !self.source.contains("fn main(") {
            src.push_str(&self.entry_point());
        }
        src
    }

    /// The name of the function a per-phase kernel's file holds (its entry point calls
    /// it; a fused kernel calls it per workgroup it stands in for).
    pub fn body_name(&self) -> String {
        format!("{}_kernel", self.name)
    }

    /// A per-phase kernel's entry point: the step info of its dispatch, then its body.
    fn entry_point(&self) -> String {
        format!(
            "\n@compute @workgroup_size(WG)\n\
             fn main(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,\n\
             \x20       @builtin(local_invocation_index) lid: u32) {{\n\
             \x20   si = step_info;\n\
             \x20   {}(wid, nwg, lid);\n}}\n",
            self.body_name()
        )
    }
}

/// Three-element link update, per link slot.
pub const LINKS: Kernel = Kernel {
    name: "links",
    path: "links.wgsl",
    source: include_str!("../../shaders/links.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};
/// Gather, contact, gravity and symplectic Euler, per node.
pub const NODES: Kernel = Kernel {
    name: "nodes",
    path: "nodes.wgsl",
    source: include_str!("../../shaders/nodes.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};
/// Per-entry tool penalties and constraint reactions at a sample time.
pub const SAMPLE_NODES: Kernel = Kernel {
    name: "sample_nodes",
    path: "sample_nodes.wgsl",
    source: include_str!("../../shaders/sample_nodes.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};
/// Per-workgroup largest displacement and speed at a sample time.
pub const HEALTH: Kernel = Kernel {
    name: "health",
    path: "health.wgsl",
    source: include_str!("../../shaders/health.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};
/// Fixed-order reduction of contributions into the sample's slots.
pub const REDUCE: Kernel = Kernel {
    name: "reduce",
    path: "reduce.wgsl",
    source: include_str!("../../shaders/reduce.wgsl"),
    uses_common: false,
    implicit: false,
    parts: &[],
};

/// The volume term, per cell (scenes with `bulk` or `bulk_viscosity`).
pub const CELLS: Kernel = Kernel {
    name: "cells",
    path: "cells.wgsl",
    source: include_str!("../../shaders/cells.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};
/// Volume tools: locate every tool voxel, sum the overlap, spread its weights.
pub const VOXEL_OVERLAP: Kernel = Kernel {
    name: "voxel_overlap",
    path: "voxel_overlap.wgsl",
    source: include_str!("../../shaders/voxel_overlap.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};
/// Distance and volume tools: the proxy, and the overlap's volume, direction and force.
pub const CONTACT_FORCE: Kernel = Kernel {
    name: "contact_force",
    path: "contact_force.wgsl",
    source: include_str!("../../shaders/contact_force.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[],
};

/// Implicit integrator: link directions, geometric stiffness and predicted tensions, per link slot.
pub const IMPLICIT_LINKS: Kernel = Kernel {
    name: "implicit_links",
    path: "implicit_links.wgsl",
    source: include_str!("../../shaders/implicit_links.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: right-hand side, diagonal and starting guess, per node.
pub const IMPLICIT_RHS: Kernel = Kernel {
    name: "implicit_rhs",
    path: "implicit_rhs.wgsl",
    source: include_str!("../../shaders/implicit_rhs.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: the matrix-free product `A p`, per node.
pub const CG_MATVEC: Kernel = Kernel {
    name: "cg_matvec",
    path: "cg/cg_matvec.wgsl",
    source: include_str!("../../shaders/cg/cg_matvec.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: the starting residual and search direction, per node.
pub const CG_START: Kernel = Kernel {
    name: "cg_start",
    path: "cg/cg_start.wgsl",
    source: include_str!("../../shaders/cg/cg_start.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: the solve's starting scalars (one workgroup).
pub const CG_BEGIN: Kernel = Kernel {
    name: "cg_begin",
    path: "cg/cg_begin.wgsl",
    source: include_str!("../../shaders/cg/cg_begin.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: the step length (one workgroup).
pub const CG_ALPHA: Kernel = Kernel {
    name: "cg_alpha",
    path: "cg/cg_alpha.wgsl",
    source: include_str!("../../shaders/cg/cg_alpha.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: iterate and residual update, per node.
pub const CG_UPDATE: Kernel = Kernel {
    name: "cg_update",
    path: "cg/cg_update.wgsl",
    source: include_str!("../../shaders/cg/cg_update.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator: convergence test and beta (one workgroup).
pub const CG_BETA: Kernel = Kernel {
    name: "cg_beta",
    path: "cg/cg_beta.wgsl",
    source: include_str!("../../shaders/cg/cg_beta.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};
/// Implicit integrator, gated solve: [`CG_BEGIN`], then every iteration's indirect
/// dispatch arguments (group 3: the even and the odd iterations' buffers).
pub const CG_OPEN: Kernel = Kernel {
    name: "cg_open",
    path: "cg/cg_open.wgsl",
    source: include_str!("../../shaders/cg/cg_open.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[CG_BEGIN],
};
/// Implicit integrator, gated solve: [`CG_BETA`], then the next iteration's indirect
/// dispatch arguments (group 3: the buffer of the next iteration's parity).
pub const CG_GATE: Kernel = Kernel {
    name: "cg_gate",
    path: "cg/cg_gate.wgsl",
    source: include_str!("../../shaders/cg/cg_gate.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[CG_BETA],
};
/// Implicit integrator: each iteration's search direction and its product, per node.
pub const CG_SEARCH: Kernel = Kernel {
    name: "cg_search",
    path: "cg/cg_search.wgsl",
    source: include_str!("../../shaders/cg/cg_search.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[CG_MATVEC],
};
/// Implicit integrator: velocities and positions at the step's end, per node.
pub const IMPLICIT_FINISH: Kernel = Kernel {
    name: "implicit_finish",
    path: "implicit_finish.wgsl",
    source: include_str!("../../shaders/implicit_finish.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[],
};

/// A batch of explicit steps in one dispatch (small lattices without contact tools).
pub const FUSED: Kernel = Kernel {
    name: "fused",
    path: "fused.wgsl",
    source: include_str!("../../shaders/fused.wgsl"),
    uses_common: true,
    implicit: false,
    parts: &[LINKS, CELLS, NODES],
};
/// A batch of implicit steps, every solver iteration, in one dispatch (small lattices
/// without contact tools).
pub const FUSED_IMPLICIT: Kernel = Kernel {
    name: "fused_implicit",
    path: "fused_implicit.wgsl",
    source: include_str!("../../shaders/fused_implicit.wgsl"),
    uses_common: true,
    implicit: true,
    parts: &[
        LINKS,
        CELLS,
        IMPLICIT_LINKS,
        IMPLICIT_RHS,
        CG_MATVEC,
        CG_START,
        CG_BEGIN,
        CG_ALPHA,
        CG_UPDATE,
        CG_BETA,
        CG_SEARCH,
        IMPLICIT_FINISH,
    ],
};

/// Every kernel.
pub const ALL: [Kernel; 22] = [
    LINKS,
    CELLS,
    NODES,
    SAMPLE_NODES,
    HEALTH,
    REDUCE,
    VOXEL_OVERLAP,
    CONTACT_FORCE,
    IMPLICIT_LINKS,
    IMPLICIT_RHS,
    CG_MATVEC,
    CG_START,
    CG_BEGIN,
    CG_ALPHA,
    CG_UPDATE,
    CG_BETA,
    CG_SEARCH,
    CG_OPEN,
    CG_GATE,
    IMPLICIT_FINISH,
    FUSED,
    FUSED_IMPLICIT,
];

/// Parses and validates a kernel with naga (no GPU needed); returns the module.
pub fn validate(kernel: &Kernel) -> std::result::Result<naga::Module, String> {
    let src = kernel.module_source();
    let module = naga::front::wgsl::parse_str(&src).map_err(|e| e.emit_to_string(&src))?;
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| e.emit_to_string(&src))?;
    Ok(module)
}
