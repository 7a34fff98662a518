//! One lattice's render state ([`SceneView`]): its uniform, index buffers, the tools'
//! solids and the arrows' lines, what to draw besides the object ([`Overlay`], built from
//! a model and a time by [`overlay_at`]) and how ([`DrawOptions`]).

use glam::{DQuat, DVec3};
use wgpu::BufferUsages as U;

use super::camera::Camera;
use super::colour::{ColourMap, RAMP};
use bytemuck::Zeroable;

use super::render::{
    BACKGROUND, FrameUniform, LatticeMesh, LineVertex, MAX_PLANES, MAX_TOOLS, Renderer,
    ToolUniform, box_size_m,
};
use super::solids::{SolidBuilder, SolidVertex};
use crate::contact::shape::Shape;
use crate::error::{Error, Result};
use crate::model::Model;

/// A distance or volume tool in its pose.
#[derive(Debug, Clone)]
pub struct ToolView {
    /// Position of the shape's centre, m.
    pub position_m: [f64; 3],
    /// Orientation.
    pub rotation: DQuat,
    /// The shape, in its own frame.
    pub shape: Shape,
}

/// What to draw besides the object, in world coordinates.
#[derive(Debug, Clone, Default)]
pub struct Overlay {
    /// Plates and the floor: inward unit normal and a point on the plane (m).
    pub planes: Vec<([f64; 3], [f64; 3])>,
    /// Distance and volume tools in their poses.
    pub tools: Vec<ToolView>,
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
    /// Tint nodes inside a tool (the plain colour map).
    pub highlight: bool,
    /// Draw the tools and their force arrows.
    pub tools: bool,
    /// What colours the object's surface.
    pub colour: ColourMap,
}

impl Default for DrawOptions {
    fn default() -> Self {
        DrawOptions {
            wireframe: false,
            highlight: true,
            tools: true,
            colour: ColourMap::default(),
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
    solids: wgpu::Buffer,
    solid_capacity: usize,
    /// Vertices of the tools' solids, then of the plates' squares.
    solid_counts: [u32; 2],
    uniform: FrameUniform,
    size_m: [f64; 3],
    nodes: usize,
    upload: Vec<[f32; 4]>,
    /// The colour maps' ranges for this model, per [`ColourMap::code`].
    ranges: [[f64; 2]; 4],
    has_volume: bool,
    /// Where in the target the object is drawn: x, y, width, height in pixels (`None`:
    /// all of it). The camera's aspect ratio should be this area's.
    pub viewport: Option<[f32; 4]>,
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
        let solid_capacity = 16_384;
        let solids = solid_buffer(device, solid_capacity);
        let s = lat.spacing_m;
        let uniform = FrameUniform {
            view_proj: [[0.0; 4]; 4],
            light: [0.3, -0.5, 0.81, 0.35],
            spacing: [s[0] as f32, s[1] as f32, s[2] as f32, 1.0],
            points: [lat.points[0], lat.points[1], lat.points[2], 0],
            counts: [0; 4],
            range: [
                0.0,
                1.0,
                model.volume.map_or(0.0, |v| v.bulk_pa) as f32,
                0.0,
            ],
            planes: [[0.0; 4]; MAX_PLANES],
            tools: [ToolUniform::zeroed(); MAX_TOOLS],
            ramp: RAMP.map(|c| [c[0], c[1], c[2], 1.0]),
            colour: [0.85, 0.68, 0.42, 1.0],
        };
        let ranges = ColourMap::ALL.map(|m| m.range(model));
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
            solids,
            solid_capacity,
            solid_counts: [0; 2],
            uniform,
            size_m: box_size_m(model),
            nodes: n,
            upload: Vec::new(),
            ranges,
            has_volume: model.volume.is_some(),
            viewport: None,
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

    /// The range the colour map `map` spans for this model (m or Pa).
    pub fn range(&self, map: ColourMap) -> [f64; 2] {
        self.ranges[map.code() as usize]
    }

    /// Sets the camera, the overlay and the options for the next [`SceneView::draw`].
    pub fn update(
        &mut self,
        device: &wgpu::Device,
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
        let map = if options.colour != ColourMap::Pressure || self.has_volume {
            options.colour
        } else {
            ColourMap::Plain
        };
        u.counts[1] = map.code();
        let r = self.ranges[map.code() as usize];
        u.range[0] = r[0] as f32;
        u.range[1] = r[1] as f32;
        let np = overlay.planes.len().min(MAX_PLANES);
        u.points[3] = np as u32;
        for (k, (n, p)) in overlay.planes.iter().take(np).enumerate() {
            let d = -(n[0] * p[0] + n[1] * p[1] + n[2] * p[2]);
            u.planes[k] = [n[0] as f32, n[1] as f32, n[2] as f32, d as f32];
        }
        let nt = overlay.tools.len().min(MAX_TOOLS);
        u.counts[0] = nt as u32;
        for (k, t) in overlay.tools.iter().take(nt).enumerate() {
            u.tools[k] = tool_uniform(t);
        }
        queue.write_buffer(&self.frame, 0, bytemuck::bytes_of(&self.uniform));
        let solids = if options.tools {
            self.overlay_solids(overlay)
        } else {
            (Vec::new(), 0)
        };
        if solids.0.len() > self.solid_capacity {
            self.solid_capacity = solids.0.len().next_power_of_two();
            self.solids = solid_buffer(device, self.solid_capacity);
        }
        self.solid_counts = [solids.1 as u32, (solids.0.len() - solids.1) as u32];
        if !solids.0.is_empty() {
            queue.write_buffer(&self.solids, 0, bytemuck::cast_slice(&solids.0));
        }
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

    /// The tools' solids (the first of the returned count of vertices) and then the
    /// plates' and the floor's squares.
    fn overlay_solids(&self, overlay: &Overlay) -> (Vec<SolidVertex>, usize) {
        let mut v = Vec::new();
        let size = DVec3::from_array(self.size_m);
        let extent = size.max_element().max(1e-6);
        let mut b = SolidBuilder {
            out: &mut v,
            colour: TOOL_COLOUR,
        };
        for t in &overlay.tools {
            let p = DVec3::from_array(t.position_m);
            b.shape(&t.shape, p, t.rotation, POINT_RADIUS * extent);
        }
        b.colour = ARROW_COLOUR;
        for (at, f) in &overlay.arrows {
            let a = DVec3::from_array(*at);
            let d = DVec3::from_array(*f) * overlay.arrow_m_per_n;
            if d.is_finite() && d.length() > 1e-6 * extent {
                b.arrow(a, a + d, ARROW_RADIUS * extent);
            }
        }
        let tools = v.len();
        let mut b = SolidBuilder {
            out: &mut v,
            colour: PLATE_COLOUR,
        };
        for (n, p) in &overlay.planes {
            let (n, p) = (DVec3::from_array(*n), DVec3::from_array(*p));
            b.plane(n, p, 0.5 * size, 0.6 * extent);
        }
        (v, tools)
    }

    /// Line segments for the plates' outlines and the force arrows.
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
        let tool_colour = [TOOL_COLOUR[0], TOOL_COLOUR[1], TOOL_COLOUR[2]];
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
        if let Some([x, y, w, h]) = self.viewport {
            pass.set_viewport(x, y, w.max(1.0), h.max(1.0), 0.0, 1.0);
        }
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
        let [tools, sheets] = self.solid_counts;
        if tools > 0 {
            pass.set_vertex_buffer(0, self.solids.slice(..));
            pass.set_pipeline(&renderer.solid);
            pass.draw(0..tools, 0..1);
            pass.set_pipeline(&renderer.ghost);
            pass.draw(0..tools, 0..1);
        }
        if self.line_count > 0 {
            pass.set_pipeline(&renderer.free);
            pass.set_vertex_buffer(0, self.lines.slice(..));
            pass.draw(0..self.line_count, 0..1);
        }
        if sheets > 0 {
            pass.set_vertex_buffer(0, self.solids.slice(..));
            pass.set_pipeline(&renderer.sheet);
            pass.draw(tools..tools + sheets, 0..1);
        }
    }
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
                o.tools.push(ToolView {
                    position_m: at,
                    rotation: pose.rotation,
                    shape: t.shape.clone(),
                });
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

/// The tools' colour (linear RGB, opaque).
pub const TOOL_COLOUR: [f32; 4] = [0.25, 0.38, 0.72, 1.0];
/// The plates' and the floor's colour (linear RGB, translucent).
pub const PLATE_COLOUR: [f32; 4] = [0.3, 0.45, 0.8, 0.28];
/// The force arrows' colour (linear RGB, opaque).
pub const ARROW_COLOUR: [f32; 4] = [0.8, 0.06, 0.05, 1.0];
/// The force arrows' shaft radius, as a share of the object's largest side.
pub const ARROW_RADIUS: f64 = 0.006;
/// A point tool's drawn radius, as a share of the object's largest side.
pub const POINT_RADIUS: f64 = 0.015;

fn solid_buffer(device: &wgpu::Device, vertices: usize) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("render tool solids"),
        size: (vertices.max(3) * std::mem::size_of::<SolidVertex>()) as u64,
        usage: U::VERTEX | U::COPY_DST,
        mapped_at_creation: false,
    })
}

/// The surface shader's view of a tool (its signed distance for the penetration map).
pub fn tool_uniform(t: &ToolView) -> ToolUniform {
    let (kind, dims) = match &t.shape {
        Shape::Point => (0.0, DVec3::ZERO),
        Shape::Box { half_m } => (1.0, *half_m),
        Shape::Sphere { radius_m } => (2.0, DVec3::new(*radius_m, 0.0, 0.0)),
        Shape::Capsule {
            radius_m,
            half_length_m,
        } => (3.0, DVec3::new(*radius_m, *half_length_m, 0.0)),
        Shape::Mesh(m) => (4.0, m.half_extents_m),
    };
    let p = t.position_m;
    let q = t.rotation;
    ToolUniform {
        centre: [p[0] as f32, p[1] as f32, p[2] as f32, kind],
        rotation: [q.x as f32, q.y as f32, q.z as f32, q.w as f32],
        dims: [dims.x as f32, dims.y as f32, dims.z as f32, 0.0],
    }
}
