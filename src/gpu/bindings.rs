//! Bind-group layouts read from the shaders themselves (naga reflection), never counted by
//! hand: every `@group(g) @binding(b)` variable a kernel declares becomes one layout entry,
//! uniform or storage (read-only unless the WGSL declares `read_write`). The host binds
//! buffers *by the WGSL variable's name* ([`BindGroupSpec::entries`]), so a buffer bound at
//! the wrong slot is an error naming both, not a silent mix-up.

use std::collections::BTreeMap;

use crate::error::{Error, Result};

/// What one binding holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BindingKind {
    /// A uniform buffer.
    Uniform,
    /// A storage buffer.
    Storage {
        /// Declared `read` (not `read_write`) in the WGSL.
        read_only: bool,
    },
}

/// One binding of a bind group, as the WGSL declares it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BindingSpec {
    /// `@binding(b)`.
    pub binding: u32,
    /// The WGSL variable's name.
    pub name: String,
    /// Uniform or storage.
    pub kind: BindingKind,
}

/// The bindings of one `@group(g)` across a set of kernels, in binding order.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BindGroupSpec {
    /// By binding number.
    pub bindings: Vec<BindingSpec>,
}

/// Every group a set of kernels declares, by group number.
pub type GroupSpecs = BTreeMap<u32, BindGroupSpec>;

/// The bindings `module` declares, by group.
pub fn reflect(module: &naga::Module) -> GroupSpecs {
    let mut groups: BTreeMap<u32, BTreeMap<u32, BindingSpec>> = BTreeMap::new();
    for (_, var) in module.global_variables.iter() {
        let Some(rb) = &var.binding else { continue };
        let kind = match var.space {
            naga::AddressSpace::Uniform => BindingKind::Uniform,
            naga::AddressSpace::Storage { access } => BindingKind::Storage {
                read_only: !access.contains(naga::StorageAccess::STORE),
            },
            _ => continue,
        };
        groups.entry(rb.group).or_default().insert(
            rb.binding,
            BindingSpec {
                binding: rb.binding,
                name: var.name.clone().unwrap_or_default(),
                kind,
            },
        );
    }
    to_specs(groups)
}

/// The union of the groups of several kernels that share layouts; kernels that declare
/// the same binding must declare it alike (name and kind).
pub fn merge(all: impl IntoIterator<Item = GroupSpecs>) -> std::result::Result<GroupSpecs, String> {
    let mut out: BTreeMap<u32, BTreeMap<u32, BindingSpec>> = BTreeMap::new();
    for specs in all {
        for (g, spec) in specs {
            let group = out.entry(g).or_default();
            for b in spec.bindings {
                match group.get(&b.binding) {
                    Some(old) if *old != b => {
                        return Err(format!(
                            "@group({g}) @binding({}) is `{}` ({:?}) in one kernel and `{}` \
                             ({:?}) in another",
                            b.binding, old.name, old.kind, b.name, b.kind
                        ));
                    }
                    _ => {
                        group.insert(b.binding, b);
                    }
                }
            }
        }
    }
    Ok(to_specs(out))
}

/// Bindings by group and binding number, as specs in binding order.
fn to_specs(groups: BTreeMap<u32, BTreeMap<u32, BindingSpec>>) -> GroupSpecs {
    groups
        .into_iter()
        .map(|(g, b)| {
            (
                g,
                BindGroupSpec {
                    bindings: b.into_values().collect(),
                },
            )
        })
        .collect()
}

impl BindGroupSpec {
    /// Storage buffers in this group.
    pub fn storage_count(&self) -> u32 {
        self.bindings
            .iter()
            .filter(|b| matches!(b.kind, BindingKind::Storage { .. }))
            .count() as u32
    }

    /// wgpu layout entries for compute; the uniforms named in `dynamic` are bound at a
    /// dynamic offset.
    pub fn layout_entries(&self, dynamic: &[&str]) -> Vec<wgpu::BindGroupLayoutEntry> {
        self.bindings
            .iter()
            .map(|b| wgpu::BindGroupLayoutEntry {
                binding: b.binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match b.kind {
                        BindingKind::Uniform => wgpu::BufferBindingType::Uniform,
                        BindingKind::Storage { read_only } => {
                            wgpu::BufferBindingType::Storage { read_only }
                        }
                    },
                    has_dynamic_offset: dynamic.contains(&b.name.as_str()),
                    min_binding_size: None,
                },
                count: None,
            })
            .collect()
    }

    /// Bind group entries from `(WGSL name, resource)` pairs, which must name every binding
    /// of the group, in binding order.
    pub fn entries<'a>(
        &self,
        resources: Vec<(&str, wgpu::BindingResource<'a>)>,
    ) -> Result<Vec<wgpu::BindGroupEntry<'a>>> {
        let names: Vec<&str> = self.bindings.iter().map(|b| b.name.as_str()).collect();
        let given: Vec<&str> = resources.iter().map(|(n, _)| *n).collect();
        if names != given {
            return Err(Error::Gpu(format!(
                "bind group mismatch: the shaders declare {names:?}, the host binds {given:?}"
            )));
        }
        Ok(self
            .bindings
            .iter()
            .zip(resources)
            .map(|(b, (_, resource))| wgpu::BindGroupEntry {
                binding: b.binding,
                resource,
            })
            .collect())
    }
}

/// The bind-group layouts of the kernels, with the shaders' specs they were made from.
#[derive(Debug)]
pub struct Layouts {
    /// Group 0 of the lattice kernels: constants and lattice state.
    pub lattice: (BindGroupSpec, wgpu::BindGroupLayout),
    /// Group 1: per-step kinematics, sample entries and contact.
    pub step: (BindGroupSpec, wgpu::BindGroupLayout),
    /// Group 0 of `reduce`.
    pub reduce: (BindGroupSpec, wgpu::BindGroupLayout),
    /// Group 2 of the implicit kernels: the solver's vectors (when the adapter has them).
    pub implicit: Option<(BindGroupSpec, wgpu::BindGroupLayout)>,
    /// Group 3 of the gated solve's `cg_open` and `cg_gate` (when the adapter runs it).
    pub gated: Option<[(BindGroupSpec, wgpu::BindGroupLayout); 2]>,
}
