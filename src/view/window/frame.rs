//! Presenting one frame: the scene through the renderer, then the egui overlay, into
//! the window's surface; and the depth target it draws against.

use super::*;

impl App {
    pub(super) fn present(
        &mut self,
        gfx: &mut Gfx,
        overlay: &crate::view::render::Overlay,
        mut out: egui::FullOutput,
    ) -> Result<()> {
        // egui's texture changes are applied (and its freed textures dropped) whether or
        // not this frame reaches the screen.
        let mut deltas = std::mem::take(&mut out.textures_delta);
        for (id, list) in deltas.set.drain() {
            for delta in &list {
                gfx.egui_renderer
                    .update_texture(&self.ctx.device, &self.ctx.queue, id, delta);
            }
        }
        for id in deltas.free.drain() {
            gfx.egui_renderer.free_texture(&id);
        }
        let frame = match gfx.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f)
            | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                gfx.surface.configure(&self.ctx.device, &gfx.config);
                return Ok(());
            }
            _ => return Ok(()),
        };
        let (w, h) = (gfx.config.width, gfx.config.height);
        let colour = frame.texture.create_view(&Default::default());
        let mut enc = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("viewer frame"),
            });
        let [vw, vh] = self.view_px(gfx);
        if let Some(view) = &mut self.view {
            view.viewport = Some([0.0, 0.0, vw as f32, vh as f32]);
            view.update(
                &self.ctx.device,
                &self.ctx.queue,
                &self.camera,
                vw as f64 / vh.max(1) as f64,
                overlay,
                self.options,
            );
            view.draw(&gfx.renderer, &mut enc, &colour, &gfx.depth, self.options);
        }
        let ppp = out.pixels_per_point;
        let jobs = self.egui.tessellate(out.shapes, ppp);
        let sd = egui_wgpu::ScreenDescriptor {
            size_in_pixels: [w, h],
            pixels_per_point: ppp,
        };
        let extra = gfx.egui_renderer.update_buffers(
            &self.ctx.device,
            &self.ctx.queue,
            &mut enc,
            &jobs,
            &sd,
        );
        {
            let mut pass = crate::view::panel::overlay_pass(&mut enc, &colour, "viewer overlay");
            gfx.egui_renderer.render(&mut pass, &jobs, &sd);
        }
        self.ctx
            .queue
            .submit(extra.into_iter().chain([enc.finish()]));
        self.ctx.queue.present(frame);
        self.ctx.take_error()
    }
}

pub(super) fn depth_view(device: &wgpu::Device, w: u32, h: u32) -> wgpu::TextureView {
    device
        .create_texture(&wgpu::TextureDescriptor {
            label: Some("viewer depth"),
            size: wgpu::Extent3d {
                width: w.max(1),
                height: h.max(1),
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        })
        .create_view(&Default::default())
}
