//! `rheotouch bench --copy`: the adapter's memory bandwidth as a buffer-to-buffer copy
//! moves it, the yardstick the GPU rows' bandwidth is a fraction of.

use std::time::Instant;

use crate::error::{Error, Result};
use crate::gpu::GpuContext;

/// One copy measurement.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CopyRow {
    /// The adapter.
    pub backend: String,
    /// Bytes per copy.
    pub bytes: u64,
    /// Copies timed.
    pub copies: u64,
    /// Bytes read plus written per second, GB/s (a copy of `bytes` moves twice that).
    pub bandwidth_gb_s: f64,
}

/// Copies a buffer of up to `max_bytes` (the adapter's storage-buffer limit below that)
/// to another, back to back, for at least `min_s` seconds after a warm-up; `Err` on a
/// device fault.
pub fn copy_bandwidth(ctx: &GpuContext, max_bytes: u64, min_s: f64) -> Result<CopyRow> {
    let limit = ctx
        .limits
        .max_buffer_size
        .min(ctx.limits.max_storage_buffer_binding_size);
    let bytes = max_bytes.min(limit) / 256 * 256;
    if bytes == 0 {
        return Err(Error::Gpu("no buffer size to copy".into()));
    }
    let buffer = |label: &str| {
        ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: bytes,
            usage: wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    };
    let (a, b) = (
        buffer("copy bench source"),
        buffer("copy bench destination"),
    );
    let run = |copies: u64| -> Result<()> {
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("copy bench"),
            });
        for k in 0..copies {
            let (src, dst) = if k % 2 == 0 { (&a, &b) } else { (&b, &a) };
            enc.copy_buffer_to_buffer(src, 0, dst, 0, bytes);
        }
        ctx.queue.submit([enc.finish()]);
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("copy bench: {e}")))?;
        ctx.take_error()
    };
    run(2)?;
    let start = Instant::now();
    let (mut copies, mut block) = (0u64, 4u64);
    loop {
        super::check_stop(0.0)?;
        run(block)?;
        copies += block;
        let t = start.elapsed().as_secs_f64();
        if t >= min_s {
            return Ok(CopyRow {
                backend: ctx.describe(),
                bytes,
                copies,
                bandwidth_gb_s: 2.0 * bytes as f64 * copies as f64 / t / 1e9,
            });
        }
        block = (block * 2).min(256);
    }
}
