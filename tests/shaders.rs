//! Every WGSL kernel parses and validates with naga, and the host mirrors of its structs
//! have the layout naga computes. Needs no GPU.

use rheotouch::gpu::layout::{
    CACC_HEADER, CONTACT_PARTS, COUT_STRIDE, COUT_TORQUE, GpuContactTool, GpuLinkCoeffs, GpuParams,
    GpuPlate, GpuRange, GpuStepInfo, WORKGROUP, WgslMirror,
};
use rheotouch::gpu::shaders::{self, ALL};
use rheotouch::schedule::{self, Folds, Phase, StepShape};

fn struct_span(module: &naga::Module, name: &str) -> Option<u32> {
    module
        .types
        .iter()
        .find_map(|(_, ty)| match (&ty.name, &ty.inner) {
            (Some(n), naga::TypeInner::Struct { span, .. }) if n == name => Some(*span),
            _ => None,
        })
}

#[test]
fn every_kernel_validates() {
    for k in ALL {
        let module = shaders::validate(&k).unwrap_or_else(|e| panic!("{}: {e}", k.name));
        let main = module
            .entry_points
            .iter()
            .find(|e| e.name == "main" && e.stage == naga::ShaderStage::Compute)
            .unwrap_or_else(|| panic!("{} has no compute entry point `main`", k.name));
        // The host sizes its dispatches by this workgroup size; the explicit fused
        // kernel is one workgroup of its own size (the host checks the adapter allows it).
        let want = if k.name == "fused" {
            rheotouch::gpu::fused::FUSED_THREADS
        } else {
            WORKGROUP
        };
        assert_eq!(main.workgroup_size, [want, 1, 1], "{}", k.name);
    }
    // Every file in shaders/ (but the render shaders) is one of the kernels or a common file.
    let mut files = wgsl_files();
    files.sort();
    let mut known: Vec<String> = ALL.iter().map(|k| k.path.to_string()).collect();
    known.extend(COMMONS.iter().map(|c| format!("{c}.wgsl")));
    known.sort();
    assert_eq!(files, known, "a shader file is not validated by this test");
}

/// The host's buffer strides are the ones the shaders index with.
#[test]
fn host_strides_match_the_shaders() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/contact_common.wgsl");
    let src = std::fs::read_to_string(path).unwrap();
    for (name, value) in [
        ("COUT_STRIDE", COUT_STRIDE as u32),
        ("CACC_HEADER", CACC_HEADER),
        ("COUT_TORQUE", COUT_TORQUE),
        ("CONTACT_PARTS", CONTACT_PARTS),
    ] {
        let line = format!("const {name}: u32 = {value}u;");
        assert!(src.contains(&line), "contact_common.wgsl lacks `{line}`");
    }
}

/// The `*_common.wgsl` files.
const COMMONS: [&str; 3] = ["common", "contact_common", "implicit_common"];

/// WGSL helper functions with no CPU function of their name, and why.
const GPU_ONLY: &[(&str, &str)] = &[
    ("linear_id", "a thread's index from its workgroup ids"),
    (
        "search_at",
        "cg.rs's cg_direction, formed per node where the GPU's product reads it",
    ),
    (
        "vec_at",
        "the product's input vector (the CPU passes a slice)",
    ),
    (
        "system_product",
        "cg.rs's cg_matvec (the GPU's two product kernels share it)",
    ),
    (
        "cg_args",
        "an iteration's indirect dispatch arguments (the CPU's solve loop runs while cg_gate gives a beta)",
    ),
    (
        "fused_step",
        "a fused kernel's step info per step of its batch (the CPU steps one by one)",
    ),
    (
        "fused_groups",
        "the workgroups a fused kernel stands in for (the CPU has none)",
    ),
    ("constraint_kin", "indexes the per-step kinematics buffer"),
    (
        "rest_position",
        "the CPU stores rest positions (Lattice::rest_m)",
    ),
    (
        "link_update",
        "links.rs's link_state and link_force (inlined in link_row and links_nodes.rs), so that it vectorises",
    ),
    (
        "gather_links",
        "nodes.rs's gather_links over slot planes (and NodeCtx::node_force per node)",
    ),
    ("cells", "Grid::cells"),
    ("node_of", "Grid::node"),
    ("node_pos", "NodeField::pos"),
    ("quat_rotate", "glam's DQuat * DVec3"),
    ("tool_header", "indexes the contact accumulator"),
    (
        "contact_tools_linear",
        "contact_force.rs's ToolTerm per tool and node, merged per node by CpuStepper::tool_terms (implicit_rhs.rs) into a sparse list the products read",
    ),
    (
        "tool_next_velocity",
        "indexes the per-step kinematics buffer (the CPU asks kinematics::contact_pose at the step's end)",
    ),
    (
        "next_speed",
        "contact_force.rs's next_vel, the chord velocity over the coming step, along the force",
    ),
    (
        "clear_tool_weights",
        "the CPU takes each node's weight as it spreads the force (contact_force.rs)",
    ),
    ("tool_kin", "indexes the per-step kinematics buffer"),
    ("corner_of", "Grid::cell_corners"),
    ("grid_of", "Lattice::grid_index"),
    (
        "cell_of_corner",
        "for_cells_of in common.rs (a loop with a closure)",
    ),
    (
        "plane_contact",
        "NodeCtx::plane_contact in nodes.rs (it reads the node context)",
    ),
    (
        "read_u64_f32",
        "64-bit fixed-point atomics; the CPU sums in f64",
    ),
    ("add_u64", "64-bit fixed-point atomics; the CPU sums in f64"),
    (
        "contact_tools_force",
        "the CPU keeps the tools' node forces in CpuContact::extra",
    ),
    (
        "note_bounds",
        "the CPU takes the box of node positions in the node kernel",
    ),
    ("object_lo", "CpuContact::object_bounds"),
    ("object_hi", "CpuContact::object_bounds"),
    ("store_none", "writes an empty result slot"),
    ("sec_x", "offsets into the solver's vector buffer"),
    ("sec_r", "offsets into the solver's vector buffer"),
    ("sec_p", "offsets into the solver's vector buffer"),
    ("sec_ap", "offsets into the solver's vector buffer"),
    ("sec_di", "offsets into the solver's vector buffer"),
    ("sec_xp", "offsets into the solver's vector buffer"),
    ("sec_z", "offsets into the solver's vector buffer"),
    ("sec_q", "offsets into the solver's vector buffer"),
    (
        "sec_search",
        "the offset of an iteration's search direction (the CPU keeps one in place)",
    ),
    (
        "friction_coef",
        "reads a tool's coefficient from its table's bits (the CPU has ContactTool::friction)",
    ),
    ("cg_finished", "the CPU loop stops instead"),
    ("wg_sum", "workgroup reduction: fixed_sum"),
    ("partials_sum", "workgroup reduction: fixed_sum"),
    ("write_partial", "workgroup reduction: fixed_sum"),
    (
        "plate_linear",
        "per plane: plane_penalty_predicted and friction_linear, summed in implicit_rhs",
    ),
    ("combine", "the CPU sums each slot in order as it goes"),
    (
        "share",
        "rheotouch::model::weights::share, used by every CPU kernel",
    ),
];

/// Every `.wgsl` file under `shaders/` but `render/`, relative to it.
fn wgsl_files() -> Vec<String> {
    let root = std::path::Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders"));
    let mut out = Vec::new();
    let mut dirs = vec![root.to_path_buf()];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                if p.file_name().unwrap() != "render" {
                    dirs.push(p);
                }
            } else {
                let rel = p
                    .strip_prefix(root)
                    .unwrap()
                    .to_string_lossy()
                    .replace('\\', "/");
                out.push(rel);
            }
        }
    }
    out
}

/// Names of the functions `wgsl` defines (but the entry point `main`).
fn wgsl_functions(wgsl: &str) -> Vec<String> {
    wgsl.lines()
        .filter_map(|l| l.strip_prefix("fn "))
        .filter_map(|l| l.split('(').next())
        .map(str::trim)
        .filter(|n| *n != "main")
        .map(String::from)
        .collect()
}

fn twin_path(wgsl_path: &str) -> String {
    let stem = match wgsl_path.split_once('/') {
        Some((folder, _)) => folder,
        None => wgsl_path.trim_end_matches(".wgsl"),
    };
    format!("{}/src/cpu/kernels/{stem}.rs", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn every_kernel_has_its_cpu_twin_with_its_functions() {
    let read = |p: &str| {
        std::fs::read_to_string(p).unwrap_or_else(|_| panic!("no CPU twin {p} for its shader"))
    };
    let mut missing = Vec::new();
    let mut check = |wgsl_path: &str, wgsl: &str, entry: Option<&str>| {
        let twin_file = twin_path(wgsl_path);
        let twin = read(&twin_file);
        let has = |name: &str| {
            twin.contains(&format!("fn {name}(")) || twin.contains(&format!("fn {name}<"))
        };
        // A per-phase kernel's body `<name>_kernel` is its entry point's twin.
        let body = entry.map(|e| format!("{e}_kernel"));
        for name in entry.into_iter().map(String::from).chain(
            wgsl_functions(wgsl)
                .into_iter()
                .filter(|f| Some(f) != body.as_ref()),
        ) {
            if !has(&name) && !GPU_ONLY.iter().any(|(g, _)| *g == name) {
                missing.push(format!("{wgsl_path}: fn {name} not in {twin_file}"));
            }
        }
    };
    for k in ALL {
        check(k.path, k.source, Some(k.name));
    }
    for (c, src) in COMMONS.iter().zip([
        shaders::COMMON,
        shaders::CONTACT_COMMON,
        shaders::IMPLICIT_COMMON,
    ]) {
        check(&format!("{c}.wgsl"), src, None);
    }
    assert!(
        missing.is_empty(),
        "kernels without a CPU twin:\n{}",
        missing.join("\n")
    );
    // Every exemption is still a WGSL function (no stale entries).
    let all_wgsl: String = ALL
        .iter()
        .map(|k| k.source)
        .chain([
            shaders::COMMON,
            shaders::CONTACT_COMMON,
            shaders::IMPLICIT_COMMON,
        ])
        .collect();
    for (g, why) in GPU_ONLY {
        assert!(
            wgsl_functions(&all_wgsl).iter().any(|f| f == g),
            "GPU_ONLY lists {g} ({why}), which no shader defines"
        );
    }
}

/// The WGSL struct `name`'s members as (name, byte offset), and its size, by naga.
fn struct_members(module: &naga::Module, name: &str) -> Option<(Vec<(String, usize)>, u32)> {
    module
        .types
        .iter()
        .find_map(|(_, ty)| match (&ty.name, &ty.inner) {
            (Some(n), naga::TypeInner::Struct { members, span }) if n == name => Some((
                members
                    .iter()
                    .map(|m| (m.name.clone().unwrap_or_default(), m.offset as usize))
                    .collect(),
                *span,
            )),
            _ => None,
        })
}

/// The host mirror `T` of WGSL struct `name` has its size and, field by field, the same
/// names at the same byte offsets.
fn assert_mirror<T: WgslMirror>(module: &naga::Module, name: &str) {
    let (members, span) =
        struct_members(module, name).unwrap_or_else(|| panic!("no WGSL struct {name}"));
    assert_eq!(span as usize, std::mem::size_of::<T>(), "size of {name}");
    let host: Vec<(String, usize)> = T::FIELDS.iter().map(|&(n, o)| (n.to_string(), o)).collect();
    assert_eq!(
        members, host,
        "{name}: WGSL members (left) against the host mirror's fields"
    );
}

#[test]
fn host_structs_match_wgsl_layout() {
    let module = shaders::validate(&shaders::LINKS).unwrap();
    assert_mirror::<GpuParams>(&module, "Params");
    assert_mirror::<GpuLinkCoeffs>(&module, "LinkCoeffs");
    assert_mirror::<GpuPlate>(&module, "Plate");
    assert_mirror::<GpuStepInfo>(&module, "StepInfo");
    assert_mirror::<GpuContactTool>(&module, "ContactTool");
    let reduce = shaders::validate(&shaders::REDUCE).unwrap();
    assert_mirror::<GpuRange>(&reduce, "Range");
    assert_eq!(
        struct_span(&module, "Params"),
        Some(std::mem::size_of::<GpuParams>() as u32)
    );
}

#[test]
fn a_broken_shader_is_reported_with_its_line() {
    let broken = shaders::Kernel {
        name: "broken",
        path: "broken.wgsl",
        source: "@compute @workgroup_size(64)\nfn main() { let x: f32 = 1u; }\n",
        uses_common: false,
        implicit: false,
        parts: &[],
    };
    let err = shaders::validate(&broken).unwrap_err();
    assert!(err.contains("2:") || err.contains("main"), "{err}");
}

#[test]
fn render_shaders_validate_and_their_frame_matches_the_host() {
    use rheotouch::view::render::{
        FrameUniform, LINES_WGSL, SOLID_WGSL, SURFACE_WGSL, ToolUniform,
    };
    let mut files: Vec<String> =
        std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/render"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
    files.sort();
    assert_eq!(
        files,
        ["common.wgsl", "lines.wgsl", "solid.wgsl", "surface.wgsl"],
        "a render shader is not validated"
    );
    for (name, src, entries) in [
        ("surface", SURFACE_WGSL, &["vs_main", "fs_main"][..]),
        ("lines", LINES_WGSL, &["vs_link", "vs_free", "fs_main"][..]),
        (
            "solid",
            SOLID_WGSL,
            &["vs_solid", "fs_main", "fs_ghost"][..],
        ),
    ] {
        let module = naga::front::wgsl::parse_str(src)
            .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(src)));
        for e in entries {
            assert!(
                module.entry_points.iter().any(|p| p.name == *e),
                "{name}: no {e}"
            );
        }
        assert_eq!(
            struct_span(&module, "Frame"),
            Some(std::mem::size_of::<FrameUniform>() as u32),
            "{name}"
        );
        assert_eq!(
            struct_span(&module, "Tool"),
            Some(std::mem::size_of::<ToolUniform>() as u32),
            "{name}"
        );
    }
}

#[test]
fn bind_group_layouts_come_from_the_shaders() {
    use rheotouch::gpu::pipelines::{lattice_kernels, reflect_kernels};
    let lattice = reflect_kernels(&lattice_kernels()).unwrap();
    let names = |g: u32| -> Vec<String> {
        lattice[&g]
            .bindings
            .iter()
            .map(|b| b.name.clone())
            .collect()
    };
    // What `gpu/state.rs` binds, by name, in binding order.
    assert_eq!(
        names(0),
        [
            "params",
            "disp",
            "vel",
            "link_force",
            "link_ext",
            "node_info",
            "cell_corner",
            "anchor"
        ]
    );
    assert_eq!(
        names(1),
        [
            "kin",
            "step_info",
            "entries",
            "contrib",
            "ctools",
            "tool_voxels",
            "cacc",
            "cout"
        ]
    );
    assert_eq!(names(2), ["cg_vec", "cg_scal"]);
    // The storage buffers an adapter must bind per stage: 14, and 16 for the implicit kernels
    // (lavapipe's GL backend binds 16).
    let storage = |g: u32| lattice[&g].storage_count();
    assert_eq!(storage(0) + storage(1), 14);
    assert_eq!(storage(0) + storage(1) + storage(2), 16);
    let reduce = reflect_kernels(&[shaders::REDUCE]).unwrap();
    let r: Vec<&str> = reduce[&0]
        .bindings
        .iter()
        .map(|b| b.name.as_str())
        .collect();
    assert_eq!(r, ["ranges", "contrib", "sample_out"]);
    // A binding declared differently by two kernels is refused.
    let clash = shaders::Kernel {
        name: "clash",
        path: "clash.wgsl",
        source: "@group(0) @binding(1) var<storage, read> other: array<f32>;\n\
                 @compute @workgroup_size(64)\nfn main() { _ = other[0]; }\n",
        uses_common: false,
        implicit: false,
        parts: &[],
    };
    let mut kernels = lattice_kernels();
    kernels.push(clash);
    let e = reflect_kernels(&kernels).unwrap_err().to_string();
    assert!(e.contains("@group(0) @binding(1)"), "{e}");
}

/// The phases a fused kernel's step loop calls, in order: each `<name>_kernel(` call mapped
/// to the schedule's phase of that kernel, repeats merged (a phase runs over its
/// workgroups, the implicit update over its many kernels).
fn fused_loop_phases(source: &str) -> Vec<Phase> {
    let body = &source[source
        .find("for (var j = 0u; j < step_info.fused_steps; j++)")
        .expect("the fused kernel's step loop")..];
    let mut phases: Vec<Phase> = Vec::new();
    let mut rest = body;
    while let Some(at) = rest.find("_kernel(") {
        let name_start = rest[..at]
            .rfind(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
            .map_or(0, |i| i + 1);
        let name = &rest[name_start..at];
        let phase = match name {
            "links" => Phase::Links { advance: true },
            "cells" => Phase::Cells,
            "nodes" => Phase::Nodes,
            n if n.starts_with("implicit_") || n.starts_with("cg_") => Phase::Implicit {
                advance_voigt: false,
            },
            other => panic!("the fused loop calls {other}_kernel, which no phase names"),
        };
        if phases.last() != Some(&phase) {
            phases.push(phase);
        }
        rest = &rest[at + 1..];
    }
    phases
}

#[test]
fn fused_kernels_step_in_the_schedules_order() {
    // An unsampled step of a scene the fused kernels take (no distance or volume tools:
    // no contact phase), its tool poses and its end in the kernels' own bookkeeping.
    for (kernel, implicit) in [(&shaders::FUSED, false), (&shaders::FUSED_IMPLICIT, true)] {
        let shape = StepShape {
            implicit,
            sample: false,
            commit: true,
            advance_links: true,
            constraints: true,
        };
        let want: Vec<Phase> = schedule::step(shape, Folds::NONE)
            .phases()
            .iter()
            .copied()
            .filter(|p| !matches!(p, Phase::ToolPoses | Phase::Contact | Phase::EndOfStep))
            .collect();
        assert_eq!(fused_loop_phases(kernel.source), want, "{}", kernel.name);
    }
}
