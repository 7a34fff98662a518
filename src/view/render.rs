//! The renderer: the deforming object's boundary faces (shaded, normals from the deformed
//! positions, coloured by a [`ColourMap`](super::colour::ColourMap)), the links as an
//! optional wireframe, the tools as solids ([`super::solids`]) and their contact-force
//! arrows. One renderer serves a window (`rheotouch view`) and offscreen frames
//! (`rheotouch run --frames`); the per-lattice state is a
//! [`SceneView`](super::scene_view::SceneView).
//!
//! The vertex stage reads node displacements from a storage buffer: with the GPU backend
//! that is the simulation's own `disp` buffer (no copy through the CPU); with the CPU
//! backend the positions are uploaded into the view's buffer once per frame.

use bytemuck::{Pod, Zeroable};

use crate::model::Model;

pub use super::scene_view::{Displacements, DrawOptions, Overlay, SceneView, ToolView, overlay_at};

/// The offscreen colour format (sRGB, 8 bits per channel).
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
/// The depth buffer's format.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Background colour (linear RGB).
pub const BACKGROUND: [f64; 3] = [0.93, 0.94, 0.96];
/// Planes (plates and the floor) the highlight tests at most.
pub const MAX_PLANES: usize = 17;
/// Distance and volume tools the surface shader tests at most.
pub const MAX_TOOLS: usize = 16;

/// Mirror of the render shaders' `Tool`.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub struct ToolUniform {
    /// Centre (m); w: shape code (0 point, 1 box, 2 sphere, 3 capsule, 4 mesh as its box).
    pub centre: [f32; 4],
    /// Orientation, unit quaternion (x, y, z, w).
    pub rotation: [f32; 4],
    /// Half edges (m), or radius and half length (m).
    pub dims: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<ToolUniform>() == 48);

/// Mirror of the render shaders' `Frame` uniform.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct FrameUniform {
    /// Clip from world (m), column-major.
    pub view_proj: [[f32; 4]; 4],
    /// Unit direction to the light, ambient share.
    pub light: [f32; 4],
    /// Lattice spacing (m), tint inside tools on (1) or off (0).
    pub spacing: [f32; 4],
    /// Points per axis, planes in use.
    pub points: [u32; 4],
    /// Tools in use, the colour map's code.
    pub counts: [u32; 4],
    /// The ramp's end values (m or Pa), the bulk modulus (Pa).
    pub range: [f32; 4],
    /// Inward normal and offset per plane (m).
    pub planes: [[f32; 4]; MAX_PLANES],
    /// The distance and volume tools.
    pub tools: [ToolUniform; MAX_TOOLS],
    /// The colour map's stops (linear RGB).
    pub ramp: [[f32; 4]; 5],
    /// The object's colour (linear RGB).
    pub colour: [f32; 4],
}

const _: () =
    assert!(std::mem::size_of::<FrameUniform>() == 64 + 5 * 16 + 17 * 16 + 16 * 48 + 5 * 16 + 16);

/// A vertex of a free line segment: position (m) and colour (linear RGB).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct LineVertex {
    /// World position, m.
    pub position: [f32; 3],
    /// Linear RGB.
    pub colour: [f32; 3],
}

/// The WGSL sources of the render pipelines, each appended to `shaders/render/common.wgsl`
/// (the frame uniform, the displacement binding, rest positions). The surface:
pub const SURFACE_WGSL: &str = concat!(
    include_str!("../../shaders/render/common.wgsl"),
    "\n",
    include_str!("../../shaders/render/surface.wgsl")
);
/// Lines: the links' wireframe and free segments.
pub const LINES_WGSL: &str = concat!(
    include_str!("../../shaders/render/common.wgsl"),
    "\n",
    include_str!("../../shaders/render/lines.wgsl")
);
/// Solids: the tools, plates and the floor.
pub const SOLID_WGSL: &str = concat!(
    include_str!("../../shaders/render/common.wgsl"),
    "\n",
    include_str!("../../shaders/render/solid.wgsl")
);

/// Render pipelines for one colour format (stateless; built once per device and format).
#[derive(Debug)]
pub struct Renderer {
    pub(super) surface: wgpu::RenderPipeline,
    pub(super) links: wgpu::RenderPipeline,
    pub(super) free: wgpu::RenderPipeline,
    /// Tools in front of the object (depth tested and written, back faces culled).
    pub(super) solid: wgpu::RenderPipeline,
    /// Tools hidden by the object inside its box (reversed depth test, blended).
    pub(super) ghost: wgpu::RenderPipeline,
    /// Plates and the floor (blended, depth tested, not written).
    pub(super) sheet: wgpu::RenderPipeline,
    pub(super) layout: wgpu::BindGroupLayout,
    /// The colour format it draws into.
    pub format: wgpu::TextureFormat,
}

impl Renderer {
    /// Builds the pipelines for `format`.
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> Renderer {
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("render frame and displacements layout"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::VERTEX,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Storage { read_only: true },
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
            ],
        });
        let pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("render"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let module = |label: &str, src: &str| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let surface_mod = module("render surface", SURFACE_WGSL);
        let lines_mod = module("render lines", LINES_WGSL);
        let solid_mod = module("render solids", SOLID_WGSL);
        let pipeline = |label: &str,
                        m: &wgpu::ShaderModule,
                        (vs, fs): (&str, &str),
                        buffers: &[wgpu::VertexBufferLayout],
                        topology: wgpu::PrimitiveTopology,
                        style: Style| {
            device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(&pl),
                vertex: wgpu::VertexState {
                    module: m,
                    entry_point: Some(vs),
                    compilation_options: Default::default(),
                    buffers: &buffers.iter().cloned().map(Some).collect::<Vec<_>>(),
                },
                primitive: wgpu::PrimitiveState {
                    topology,
                    cull_mode: style.cull.then_some(wgpu::Face::Back),
                    ..Default::default()
                },
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(style.depth_write),
                    depth_compare: Some(style.compare),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: m,
                    entry_point: Some(fs),
                    compilation_options: Default::default(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format,
                        blend: style.blend.then_some(wgpu::BlendState::ALPHA_BLENDING),
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
        };
        let line_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<LineVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3],
        };
        let solid_layout = wgpu::VertexBufferLayout {
            array_stride: std::mem::size_of::<super::solids::SolidVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4],
        };
        use wgpu::PrimitiveTopology::{LineList, TriangleList};
        let opaque = Style {
            compare: wgpu::CompareFunction::LessEqual,
            depth_write: true,
            blend: false,
            cull: false,
        };
        let solid = |fs, style| {
            let layout = [solid_layout.clone()];
            pipeline(
                "render tool solids",
                &solid_mod,
                ("vs_solid", fs),
                &layout,
                TriangleList,
                style,
            )
        };
        Renderer {
            surface: pipeline(
                "render object surface",
                &surface_mod,
                ("vs_main", "fs_main"),
                &[],
                TriangleList,
                opaque,
            ),
            links: pipeline(
                "render link wireframe",
                &lines_mod,
                ("vs_link", "fs_main"),
                &[],
                LineList,
                opaque,
            ),
            free: pipeline(
                "render force arrows",
                &lines_mod,
                ("vs_free", "fs_main"),
                &[line_layout],
                LineList,
                opaque,
            ),
            solid: solid(
                "fs_main",
                Style {
                    cull: true,
                    ..opaque
                },
            ),
            ghost: solid(
                "fs_ghost",
                Style {
                    compare: wgpu::CompareFunction::Greater,
                    depth_write: false,
                    blend: true,
                    cull: true,
                },
            ),
            sheet: solid(
                "fs_main",
                Style {
                    depth_write: false,
                    blend: true,
                    ..opaque
                },
            ),
            layout,
            format,
        }
    }
}

/// How a pipeline tests depth and blends.
#[derive(Debug, Clone, Copy)]
struct Style {
    compare: wgpu::CompareFunction,
    depth_write: bool,
    blend: bool,
    cull: bool,
}

/// Index lists of a lattice: two triangles per boundary quad, two ends per link.
#[derive(Debug, Clone)]
pub struct LatticeMesh {
    /// Triangle list over node indices.
    pub triangles: Vec<u32>,
    /// Line list over node indices (every link).
    pub links: Vec<u32>,
}

impl LatticeMesh {
    /// The boundary faces and links of `model`'s lattice.
    pub fn of(model: &Model) -> LatticeMesh {
        let lat = &model.lattice;
        let p = lat.points.map(|v| v as usize);
        let idx = |x: usize, y: usize, z: usize| (x + p[0] * (y + p[1] * z)) as u32;
        let mut triangles = Vec::new();
        // Per axis a, the two faces at its ends, each a grid over the other two axes.
        for a in 0..3 {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            let ends: Vec<usize> = if p[a] > 1 { vec![0, p[a] - 1] } else { vec![0] };
            for &e in &ends {
                for j in 0..p[b].saturating_sub(1) {
                    for k in 0..p[c].saturating_sub(1) {
                        let at = |jj: usize, kk: usize| {
                            let mut g = [0usize; 3];
                            g[a] = e;
                            g[b] = jj;
                            g[c] = kk;
                            idx(g[0], g[1], g[2])
                        };
                        let q = [at(j, k), at(j + 1, k), at(j + 1, k + 1), at(j, k + 1)];
                        triangles.extend_from_slice(&[q[0], q[1], q[2], q[0], q[2], q[3]]);
                    }
                }
            }
        }
        let f = lat.slots_per_node();
        let mut links = Vec::with_capacity(2 * lat.link_count);
        for a in 0..lat.node_count() {
            for o in 0..f {
                if lat.node_mask[a] & (1 << o) != 0 {
                    links.push(a as u32);
                    links.push((a as i64 + lat.offset_delta[o]) as u32);
                }
            }
        }
        LatticeMesh { triangles, links }
    }
}

/// The lattice's box at rest (m): spacing times intervals per axis.
pub fn box_size_m(model: &Model) -> [f64; 3] {
    let l = &model.lattice;
    [0, 1, 2].map(|a| l.spacing_m[a] * (l.points[a].max(1) - 1) as f64)
}
