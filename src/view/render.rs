//! The renderer: the deforming object's boundary faces (shaded, normals from the deformed
//! positions), the links as an optional wireframe, the tools and their contact-force
//! arrows, penetration highlighted. One renderer serves a window (`rheotouch view`) and
//! offscreen frames (`rheotouch run --frames`).
//!
//! The vertex stage reads node displacements from a storage buffer: with the GPU backend
//! that is the simulation's own `disp` buffer (no copy through the CPU); with the CPU
//! backend the positions are uploaded into the view's buffer once per frame.

use bytemuck::{Pod, Zeroable};
use glam::{DQuat, DVec3};
use wgpu::BufferUsages as U;

use super::camera::Camera;
use crate::error::{Error, Result};
use crate::model::Model;

/// The offscreen colour format (sRGB, 8 bits per channel).
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
/// The depth buffer's format.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Background colour (linear RGB).
pub const BACKGROUND: [f64; 3] = [0.93, 0.94, 0.96];
/// Planes (plates and the floor) the highlight tests at most.
pub const MAX_PLANES: usize = 17;
/// Tool bounding spheres the highlight tests at most.
pub const MAX_SPHERES: usize = 16;

/// Mirror of the render shaders' `Frame` uniform.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct FrameUniform {
    /// Clip from world (m), column-major.
    pub view_proj: [[f32; 4]; 4],
    /// Unit direction to the light, ambient share.
    pub light: [f32; 4],
    /// Lattice spacing (m), highlight on (1) or off (0).
    pub spacing: [f32; 4],
    /// Points per axis, planes in use.
    pub points: [u32; 4],
    /// Spheres in use.
    pub counts: [u32; 4],
    /// Inward normal and offset per plane (m).
    pub planes: [[f32; 4]; MAX_PLANES],
    /// Centre (m) and radius (m) per tool.
    pub spheres: [[f32; 4]; MAX_SPHERES],
    /// The object's colour (linear RGB).
    pub colour: [f32; 4],
}

const _: () = assert!(std::mem::size_of::<FrameUniform>() == 64 + 4 * 16 + 17 * 16 + 16 * 16 + 16);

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

/// Render pipelines for one colour format (stateless; built once per device and format).
#[derive(Debug)]
pub struct Renderer {
    surface: wgpu::RenderPipeline,
    links: wgpu::RenderPipeline,
    free: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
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
        let depth = |write: bool| {
            Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(write),
                depth_compare: Some(wgpu::CompareFunction::LessEqual),
                stencil: Default::default(),
                bias: Default::default(),
            })
        };
        let target = [Some(wgpu::ColorTargetState {
            format,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        })];
        let pipeline = |label: &str,
                        m: &wgpu::ShaderModule,
                        vs: &str,
                        buffers: &[wgpu::VertexBufferLayout],
                        topology: wgpu::PrimitiveTopology| {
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
                    ..Default::default()
                },
                depth_stencil: depth(true),
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: m,
                    entry_point: Some("fs_main"),
                    compilation_options: Default::default(),
                    targets: &target,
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
        Renderer {
            surface: pipeline(
                "render object surface",
                &surface_mod,
                "vs_main",
                &[],
                wgpu::PrimitiveTopology::TriangleList,
            ),
            links: pipeline(
                "render link wireframe",
                &lines_mod,
                "vs_link",
                &[],
                wgpu::PrimitiveTopology::LineList,
            ),
            free: pipeline(
                "render tools and force arrows",
                &lines_mod,
                "vs_free",
                &[line_layout],
                wgpu::PrimitiveTopology::LineList,
            ),
            layout,
            format,
        }
    }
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

/// What to draw besides the object, in world coordinates.
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// Plates and the floor: inward unit normal and a point on the plane (m).
    pub planes: Vec<([f64; 3], [f64; 3])>,
    /// Distance and volume tools: position (m), orientation, half extents (m; zero for a
    /// point).
    pub tools: Vec<([f64; 3], DQuat, [f64; 3])>,
    /// Force arrows: where (m) and the force on the tool (N).
    pub arrows: Vec<([f64; 3], [f64; 3])>,
    /// Arrow length per newton, m/N.
    pub arrow_m_per_n: f64,
}

/// Drawing options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DrawOptions {
    /// Draw the links as a wireframe.
    pub wireframe: bool,
    /// Tint nodes inside a tool.
    pub highlight: bool,
    /// Draw the tools and their force arrows.
    pub tools: bool,
}

impl Default for DrawOptions {
    fn default() -> Self {
        DrawOptions {
            wireframe: false,
            highlight: true,
            tools: true,
        }
    }
}

/// Where the view reads node displacements from.
#[derive(Debug)]
pub enum Displacements {
    /// The GPU stepper's own buffer (vec4 per node, m), on the renderer's device.
    Simulation(wgpu::Buffer),
    /// A buffer of the view's own, filled by [`SceneView::upload_displacements`].
    Upload,
}

/// One lattice's render state: uniform, bind group, index buffers, overlay vertices.
#[derive(Debug)]
pub struct SceneView {
    frame: wgpu::Buffer,
    disp: wgpu::Buffer,
    owns_disp: bool,
    bind_group: wgpu::BindGroup,
    triangles: wgpu::Buffer,
    triangle_count: u32,
    links: wgpu::Buffer,
    link_count: u32,
    lines: wgpu::Buffer,
    line_capacity: usize,
    line_count: u32,
    uniform: FrameUniform,
    size_m: [f64; 3],
    nodes: usize,
    upload: Vec<[f32; 4]>,
}

impl SceneView {
    /// Render state for `model`, reading displacements from `disp`.
    pub fn new(
        renderer: &Renderer,
        device: &wgpu::Device,
        model: &Model,
        disp: Displacements,
    ) -> Result<SceneView> {
        use wgpu::util::DeviceExt;
        let lat = &model.lattice;
        let n = lat.node_count();
        let (disp, owns_disp) = match disp {
            Displacements::Simulation(b) => {
                if b.size() < (n * 16) as u64 {
                    return Err(Error::Gpu(format!(
                        "the displacement buffer holds {} bytes, the lattice needs {}",
                        b.size(),
                        n * 16
                    )));
                }
                (b, false)
            }
            Displacements::Upload => (
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some("render node displacements"),
                    size: (n.max(1) * 16) as u64,
                    usage: U::STORAGE | U::COPY_DST,
                    mapped_at_creation: false,
                }),
                true,
            ),
        };
        let mesh = LatticeMesh::of(model);
        let index = |label: &str, v: &[u32]| {
            let data: &[u32] = if v.is_empty() { &[0, 0] } else { v };
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::cast_slice(data),
                usage: U::INDEX,
            })
        };
        let frame = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render frame"),
            size: std::mem::size_of::<FrameUniform>() as u64,
            usage: U::UNIFORM | U::COPY_DST,
            mapped_at_creation: false,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("render frame and displacements"),
            layout: &renderer.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: frame.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: disp.as_entire_binding(),
                },
            ],
        });
        let line_capacity = 4096;
        let lines = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("render tool and arrow lines"),
            size: (line_capacity * std::mem::size_of::<LineVertex>()) as u64,
            usage: U::VERTEX | U::COPY_DST,
            mapped_at_creation: false,
        });
        let s = lat.spacing_m;
        let uniform = FrameUniform {
            view_proj: [[0.0; 4]; 4],
            light: [0.3, -0.5, 0.81, 0.35],
            spacing: [s[0] as f32, s[1] as f32, s[2] as f32, 1.0],
            points: [lat.points[0], lat.points[1], lat.points[2], 0],
            counts: [0; 4],
            planes: [[0.0; 4]; MAX_PLANES],
            spheres: [[0.0; 4]; MAX_SPHERES],
            colour: [0.85, 0.68, 0.42, 1.0],
        };
        Ok(SceneView {
            triangles: index("render boundary triangles", &mesh.triangles),
            triangle_count: mesh.triangles.len() as u32,
            links: index("render link pairs", &mesh.links),
            link_count: mesh.links.len() as u32,
            frame,
            disp,
            owns_disp,
            bind_group,
            lines,
            line_capacity,
            line_count: 0,
            uniform,
            size_m: box_size_m(model),
            nodes: n,
            upload: Vec::new(),
        })
    }

    /// Uploads node displacements (m) for the CPU path; refused for a view that reads the
    /// simulation's buffer.
    pub fn upload_displacements(&mut self, queue: &wgpu::Queue, disp_m: &[[f64; 3]]) -> Result<()> {
        if !self.owns_disp {
            return Err(Error::Gpu(
                "this view reads the GPU stepper's displacements directly".into(),
            ));
        }
        if disp_m.len() != self.nodes {
            return Err(Error::Gpu(format!(
                "{} displacements for a lattice of {} nodes",
                disp_m.len(),
                self.nodes
            )));
        }
        self.upload.clear();
        self.upload.extend(
            disp_m
                .iter()
                .map(|u| [u[0] as f32, u[1] as f32, u[2] as f32, 0.0]),
        );
        if !self.upload.is_empty() {
            queue.write_buffer(&self.disp, 0, bytemuck::cast_slice(&self.upload));
        }
        Ok(())
    }

    /// The object's extent, m.
    pub fn size_m(&self) -> [f64; 3] {
        self.size_m
    }

    /// Sets the camera, the overlay and the options for the next [`SceneView::draw`].
    pub fn update(
        &mut self,
        queue: &wgpu::Queue,
        camera: &Camera,
        aspect: f64,
        overlay: &Overlay,
        options: DrawOptions,
    ) {
        let u = &mut self.uniform;
        u.view_proj = camera.view_proj_f32(aspect).to_cols_array_2d();
        let (right, up) = camera.right_up();
        let l = (0.4 * right + 0.6 * up + camera.back()).normalize();
        u.light = [l.x as f32, l.y as f32, l.z as f32, 0.35];
        u.spacing[3] = options.highlight as u32 as f32;
        let np = overlay.planes.len().min(MAX_PLANES);
        u.points[3] = np as u32;
        for (k, (n, p)) in overlay.planes.iter().take(np).enumerate() {
            let d = -(n[0] * p[0] + n[1] * p[1] + n[2] * p[2]);
            u.planes[k] = [n[0] as f32, n[1] as f32, n[2] as f32, d as f32];
        }
        let ns = overlay.tools.len().min(MAX_SPHERES);
        u.counts[0] = ns as u32;
        for (k, (c, _, half)) in overlay.tools.iter().take(ns).enumerate() {
            let r = DVec3::from_array(*half).length();
            u.spheres[k] = [c[0] as f32, c[1] as f32, c[2] as f32, r as f32];
        }
        queue.write_buffer(&self.frame, 0, bytemuck::bytes_of(&self.uniform));
        let lines = if options.tools {
            self.overlay_lines(overlay)
        } else {
            Vec::new()
        };
        let n = lines.len().min(self.line_capacity) & !1;
        self.line_count = n as u32;
        if n > 0 {
            queue.write_buffer(&self.lines, 0, bytemuck::cast_slice(&lines[..n]));
        }
    }

    /// Line segments for the tools and the force arrows.
    fn overlay_lines(&self, overlay: &Overlay) -> Vec<LineVertex> {
        let mut v = Vec::new();
        let mut seg = |a: DVec3, b: DVec3, c: [f32; 3]| {
            v.push(LineVertex {
                position: a.as_vec3().to_array(),
                colour: c,
            });
            v.push(LineVertex {
                position: b.as_vec3().to_array(),
                colour: c,
            });
        };
        let size = DVec3::from_array(self.size_m);
        let centre = 0.5 * size;
        let extent = size.max_element().max(1e-6);
        let tool_colour = [0.2, 0.35, 0.75];
        for (n, p) in &overlay.planes {
            let n = DVec3::from_array(*n);
            let p = DVec3::from_array(*p);
            // A square in the plane, centred where the object's centre projects onto it.
            let c = centre - (centre - p).dot(n) * n;
            let a = n.any_orthonormal_vector();
            let b = n.cross(a);
            let h = 0.6 * extent;
            let q = [
                c + h * (a + b),
                c + h * (a - b),
                c + h * (-a - b),
                c + h * (-a + b),
            ];
            for k in 0..4 {
                seg(q[k], q[(k + 1) % 4], tool_colour);
            }
            seg(q[0], q[2], tool_colour);
        }
        for (c, rot, half) in &overlay.tools {
            let c = DVec3::from_array(*c);
            let h = DVec3::from_array(*half);
            if h.length() == 0.0 {
                let s = 0.02 * extent;
                for axis in [DVec3::X, DVec3::Y, DVec3::Z] {
                    seg(c - s * axis, c + s * axis, tool_colour);
                }
                continue;
            }
            let corner = |i: usize| {
                let s = DVec3::new(
                    if i & 1 == 0 { -1.0 } else { 1.0 },
                    if i & 2 == 0 { -1.0 } else { 1.0 },
                    if i & 4 == 0 { -1.0 } else { 1.0 },
                );
                c + *rot * (s * h)
            };
            for i in 0..8usize {
                for bit in [1usize, 2, 4] {
                    if i & bit == 0 {
                        seg(corner(i), corner(i | bit), tool_colour);
                    }
                }
            }
        }
        let arrow_colour = [0.85, 0.1, 0.1];
        for (at, f) in &overlay.arrows {
            let a = DVec3::from_array(*at);
            let d = DVec3::from_array(*f) * overlay.arrow_m_per_n;
            let len = d.length();
            if !(len > 1e-9 && len.is_finite()) {
                continue;
            }
            let b = a + d;
            seg(a, b, arrow_colour);
            let dir = d / len;
            let side = dir.any_orthonormal_vector();
            let other = dir.cross(side);
            let head = 0.2 * len;
            for s in [side, -side, other, -other] {
                seg(b, b - head * dir + 0.5 * head * s, arrow_colour);
            }
        }
        v
    }

    /// Records the draw into `encoder`: clears `colour` and `depth`, draws the surface,
    /// the optional wireframe and the overlay lines.
    pub fn draw(
        &self,
        renderer: &Renderer,
        encoder: &mut wgpu::CommandEncoder,
        colour: &wgpu::TextureView,
        depth: &wgpu::TextureView,
        options: DrawOptions,
    ) {
        let bg = BACKGROUND;
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("render lattice"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: colour,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: bg[0],
                        g: bg[1],
                        b: bg[2],
                        a: 1.0,
                    }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.bind_group, &[]);
        if self.triangle_count > 0 {
            pass.set_pipeline(&renderer.surface);
            pass.set_index_buffer(self.triangles.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..self.triangle_count, 0, 0..1);
        }
        if (options.wireframe || self.triangle_count == 0) && self.link_count > 0 {
            pass.set_pipeline(&renderer.links);
            pass.set_index_buffer(self.links.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..self.link_count, 0, 0..1);
        }
        if self.line_count > 0 {
            pass.set_pipeline(&renderer.free);
            pass.set_vertex_buffer(0, self.lines.slice(..));
            pass.draw(0..self.line_count, 0..1);
        }
    }
}

/// The lattice's box at rest (m): spacing times intervals per axis.
pub fn box_size_m(model: &Model) -> [f64; 3] {
    let l = &model.lattice;
    [0, 1, 2].map(|a| l.spacing_m[a] * (l.points[a].max(1) - 1) as f64)
}

/// The overlay for `model` at time `t_s` with the forces of `sample`: plates and the floor,
/// the distance and volume tools at their keyframed poses (or `positions`, per scene tool,
/// where given), and one force arrow per tool at its contact point (plates: where the
/// object's centre projects onto the plate).
pub fn overlay_at(
    model: &Model,
    t_s: f64,
    sample: Option<&crate::Sample>,
    positions: &[Option<[f64; 3]>],
    arrow_m_per_n: f64,
) -> Overlay {
    use crate::model::ToolSlot;
    let mut o = Overlay {
        arrow_m_per_n,
        ..Default::default()
    };
    let centre = DVec3::from_array(box_size_m(model)) * 0.5;
    for (k, slot) in model.tool_slots.iter().enumerate() {
        let given = positions.get(k).copied().flatten();
        let force = sample.and_then(|s| s.tool_force_n.get(k).copied());
        match *slot {
            ToolSlot::Plate(i) => {
                let p = &model.plates[i];
                let at = given.unwrap_or_else(|| p.track.at(t_s));
                o.planes.push((p.normal, at));
                if let Some(f) = force {
                    let n = DVec3::from_array(p.normal);
                    let pt = DVec3::from_array(at);
                    let c = centre - (centre - pt).dot(n) * n;
                    o.arrows.push((c.to_array(), f));
                }
            }
            ToolSlot::Contact(i) => {
                let t = &model.contact_tools[i];
                let pose = t.pose_at(t_s, model.h_s);
                let at = given.unwrap_or(pose.position_m.to_array());
                let half = t.shape.half_extents_m().to_array();
                o.tools.push((at, pose.rotation, half));
                if let Some(f) = force {
                    let point = sample
                        .and_then(|s| s.tool_point_m.get(k).copied().flatten())
                        .unwrap_or(at);
                    o.arrows.push((point, f));
                }
            }
        }
    }
    if let Some(fl) = &model.floor {
        o.planes.push((fl.normal, fl.point));
    }
    o
}
