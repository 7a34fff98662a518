//! Headless rendering: an offscreen colour and depth target read back as RGBA rows, and
//! the PNG writer for the frames (`rheotouch run --frames`).

use wgpu::BufferUsages as U;

use super::render::{DEPTH_FORMAT, DrawOptions, OFFSCREEN_FORMAT, Renderer, SceneView};
use crate::error::{Error, Result};

/// Drawing over a frame after the scene (the headless overlay): records into the encoder
/// over the colour view and returns command buffers to submit before it.
pub type OverlayPass<'a> =
    &'a mut dyn FnMut(&mut wgpu::CommandEncoder, &wgpu::TextureView) -> Vec<wgpu::CommandBuffer>;

/// An offscreen colour and depth target with a readback buffer.
#[derive(Debug)]
pub struct Offscreen {
    colour: wgpu::Texture,
    depth: wgpu::Texture,
    readback: wgpu::Buffer,
    /// Pixels.
    pub width: u32,
    /// Pixels.
    pub height: u32,
    row_bytes: u32,
}

impl Offscreen {
    /// A `width` x `height` target in [`OFFSCREEN_FORMAT`].
    pub fn new(device: &wgpu::Device, width: u32, height: u32) -> Result<Offscreen> {
        let max = device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(Error::invalid(
                "frame size",
                format!("{width}x{height} pixels: each side must be 1 to {max}"),
            ));
        }
        let tex = |label: &str, format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d {
                    width,
                    height,
                    depth_or_array_layers: 1,
                },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let colour = tex(
            "offscreen frame",
            OFFSCREEN_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        );
        let depth = tex(
            "offscreen depth",
            DEPTH_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let row_bytes = (4 * width).div_ceil(256) * 256;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("offscreen frame readback"),
            size: (row_bytes * height) as u64,
            usage: U::MAP_READ | U::COPY_DST,
            mapped_at_creation: false,
        });
        Ok(Offscreen {
            colour,
            depth,
            readback,
            width,
            height,
            row_bytes,
        })
    }

    /// Aspect ratio, width / height.
    pub fn aspect(&self) -> f64 {
        self.width as f64 / self.height as f64
    }

    /// Draws `view`, then `overlay` (recording into the same encoder over the frame; it
    /// returns command buffers to submit first), and reads the frame back as RGBA rows
    /// (sRGB, top row first). Blocks until the GPU is done: for headless frames, never in
    /// a servo or physics loop.
    pub fn render(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        renderer: &Renderer,
        view: &SceneView,
        options: DrawOptions,
        overlay: Option<OverlayPass<'_>>,
    ) -> Result<Vec<u8>> {
        let cv = self.colour.create_view(&Default::default());
        let dv = self.depth.create_view(&Default::default());
        let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("offscreen frame"),
        });
        view.draw(renderer, &mut enc, &cv, &dv, options);
        let first = match overlay {
            Some(pass) => pass(&mut enc, &cv),
            None => Vec::new(),
        };
        enc.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.colour,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.row_bytes),
                    rows_per_image: Some(self.height),
                },
            },
            wgpu::Extent3d {
                width: self.width,
                height: self.height,
                depth_or_array_layers: 1,
            },
        );
        queue.submit(first.into_iter().chain([enc.finish()]));
        let (tx, rx) = std::sync::mpsc::channel();
        self.readback
            .slice(..)
            .map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send(r);
            });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for a frame: {e}")))?;
        // Another thread sharing the device may still be about to call the callback (see
        // gpu::readback::wait_mapped): wait for it, within a minute.
        rx.recv_timeout(std::time::Duration::from_secs(60))
            .map_err(|_| Error::Gpu("the frame readback did not finish within 60 s".into()))?
            .map_err(|e| Error::Gpu(format!("mapping the frame: {e}")))?;
        let mut out = Vec::with_capacity((4 * self.width * self.height) as usize);
        {
            let data = self
                .readback
                .slice(..)
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("reading the frame: {e:?}")))?;
            for row in 0..self.height as usize {
                let start = row * self.row_bytes as usize;
                out.extend_from_slice(&data[start..start + 4 * self.width as usize]);
            }
        }
        self.readback.unmap();
        Ok(out)
    }
}

/// Writes RGBA rows as a PNG file.
pub fn write_png(path: &std::path::Path, width: u32, height: u32, rgba: &[u8]) -> Result<()> {
    let err = |m: String| Error::Output {
        path: path.display().to_string(),
        message: m,
    };
    let mut bytes = Vec::with_capacity(rgba.len() / 4 + 1024);
    {
        let mut enc = png::Encoder::new(&mut bytes, width, height);
        enc.set_color(png::ColorType::Rgba);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut w = enc.write_header().map_err(|e| err(e.to_string()))?;
        w.write_image_data(rgba).map_err(|e| err(e.to_string()))?;
        w.finish().map_err(|e| err(e.to_string()))?;
    }
    crate::output::atomic::write(path, &bytes)
}
