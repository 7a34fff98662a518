//! Every WGSL kernel parses and validates with naga, and the host mirrors of its structs
//! have the layout naga computes. Needs no GPU.

use rheotouch::gpu::layout::{
    GpuContactTool, GpuParams, GpuPlate, GpuRange, GpuStepInfo, WORKGROUP,
};
use rheotouch::gpu::shaders::{self, ALL};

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
        // The host sizes its dispatches by this workgroup size.
        assert_eq!(main.workgroup_size, [WORKGROUP, 1, 1], "{}", k.name);
    }
    // Every file in shaders/ is one of the kernels (or a common file).
    let mut files: Vec<String> = std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders"))
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let mut known: Vec<String> = ALL.iter().map(|k| format!("{}.wgsl", k.name)).collect();
    known.push("common.wgsl".into());
    known.push("contact_common.wgsl".into());
    known.push("implicit_common.wgsl".into());
    known.sort();
    assert_eq!(files, known, "a shader file is not validated by this test");
}

#[test]
fn host_structs_match_wgsl_layout() {
    let module = shaders::validate(&shaders::LINKS).unwrap();
    assert_eq!(
        struct_span(&module, "Params"),
        Some(std::mem::size_of::<GpuParams>() as u32)
    );
    assert_eq!(
        struct_span(&module, "Plate"),
        Some(std::mem::size_of::<GpuPlate>() as u32)
    );
    assert_eq!(
        struct_span(&module, "StepInfo"),
        Some(std::mem::size_of::<GpuStepInfo>() as u32)
    );
    let reduce = shaders::validate(&shaders::REDUCE).unwrap();
    assert_eq!(
        struct_span(&reduce, "Range"),
        Some(std::mem::size_of::<GpuRange>() as u32)
    );
    assert_eq!(
        struct_span(&module, "ContactTool"),
        Some(std::mem::size_of::<GpuContactTool>() as u32)
    );
}

#[test]
fn a_broken_shader_is_reported_with_its_line() {
    let broken = shaders::Kernel {
        name: "broken",
        source: "@compute @workgroup_size(64)\nfn main() { let x: f32 = 1u; }\n",
        uses_common: false,
        implicit: false,
    };
    let err = shaders::validate(&broken).unwrap_err();
    assert!(err.contains("2:") || err.contains("main"), "{err}");
}

#[test]
fn render_shaders_validate_and_their_frame_matches_the_host() {
    use rheotouch::view::render::{FrameUniform, LINES_WGSL, SURFACE_WGSL};
    let mut files: Vec<String> =
        std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/shaders/render"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
    files.sort();
    assert_eq!(
        files,
        ["common.wgsl", "lines.wgsl", "surface.wgsl"],
        "a render shader is not validated"
    );
    for (name, src, entries) in [
        ("surface", SURFACE_WGSL, &["vs_main", "fs_main"][..]),
        ("lines", LINES_WGSL, &["vs_link", "vs_free", "fs_main"][..]),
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
    }
}
