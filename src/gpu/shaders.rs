//! The WGSL sources, one file per kernel, each appended to `common.wgsl`.

/// Structs, bindings and functions shared by the lattice kernels.
pub const COMMON: &str = include_str!("../../shaders/common.wgsl");
/// Contact bindings and geometry, appended to [`COMMON`] for the lattice kernels.
pub const CONTACT_COMMON: &str = include_str!("../../shaders/contact_common.wgsl");

/// A compute kernel's source.
#[derive(Debug, Clone, Copy)]
pub struct Kernel {
    /// Name (the physics phase it implements).
    pub name: &'static str,
    /// The kernel file's text.
    pub source: &'static str,
    /// Whether it is appended to `common.wgsl` and `contact_common.wgsl`.
    pub uses_common: bool,
}

impl Kernel {
    /// The complete WGSL module text.
    pub fn module_source(&self) -> String {
        if self.uses_common {
            format!("{COMMON}\n{CONTACT_COMMON}\n{}", self.source)
        } else {
            self.source.to_string()
        }
    }
}

/// Three-element link update, per link slot.
pub const LINKS: Kernel = Kernel {
    name: "links",
    source: include_str!("../../shaders/links.wgsl"),
    uses_common: true,
};
/// Gather, contact, gravity and symplectic Euler, per node.
pub const NODES: Kernel = Kernel {
    name: "nodes",
    source: include_str!("../../shaders/nodes.wgsl"),
    uses_common: true,
};
/// Per-entry tool penalties and constraint reactions at a sample time.
pub const SAMPLE_NODES: Kernel = Kernel {
    name: "sample_nodes",
    source: include_str!("../../shaders/sample_nodes.wgsl"),
    uses_common: true,
};
/// Per-workgroup largest displacement and speed at a sample time.
pub const HEALTH: Kernel = Kernel {
    name: "health",
    source: include_str!("../../shaders/health.wgsl"),
    uses_common: true,
};
/// Fixed-order reduction of contributions into the sample's slots.
pub const REDUCE: Kernel = Kernel {
    name: "reduce",
    source: include_str!("../../shaders/reduce.wgsl"),
    uses_common: false,
};

/// Volume tools: locate every tool voxel, sum the overlap, spread its weights.
pub const VOXEL_OVERLAP: Kernel = Kernel {
    name: "voxel_overlap",
    source: include_str!("../../shaders/voxel_overlap.wgsl"),
    uses_common: true,
};
/// Distance and volume tools: the proxy, and the overlap's volume, direction and force.
pub const CONTACT_FORCE: Kernel = Kernel {
    name: "contact_force",
    source: include_str!("../../shaders/contact_force.wgsl"),
    uses_common: true,
};

/// Every kernel.
pub const ALL: [Kernel; 7] = [
    LINKS,
    NODES,
    SAMPLE_NODES,
    HEALTH,
    REDUCE,
    VOXEL_OVERLAP,
    CONTACT_FORCE,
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
