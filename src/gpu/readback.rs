//! Getting results off the GPU without stalling: a ring of staging buffers that sample
//! copies land in and are mapped asynchronously (the newest finished one is taken, nothing
//! waits unless asked to), and a blocking read of a whole state buffer for the rarer
//! full-state queries. A failed map is an error, never zeros passed off as data.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use wgpu::BufferUsages as U;

use super::GpuContext;
use crate::error::{Error, Result};

/// Map status: pending.
const PENDING: u8 = 0;
/// Map status: mapped.
const MAPPED: u8 = 1;
/// Map status: failed.
const FAILED: u8 = 2;

/// One staging buffer of the ring.
#[derive(Debug)]
struct Staging {
    buffer: wgpu::Buffer,
    status: Arc<AtomicU8>,
    step: u64,
}

/// Staging buffers that sample copies land in, mapped asynchronously, taken in order.
#[derive(Debug)]
pub struct ReadbackRing {
    slots: Vec<Staging>,
    in_flight: VecDeque<usize>,
    free: Vec<usize>,
}

impl ReadbackRing {
    /// `count` staging buffers of `bytes` bytes each.
    pub fn new(d: &wgpu::Device, bytes: u64, count: usize) -> ReadbackRing {
        let slots = (0..count)
            .map(|k| Staging {
                buffer: d.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("sample staging {k}")),
                    size: bytes,
                    usage: U::MAP_READ | U::COPY_DST,
                    mapped_at_creation: false,
                }),
                status: Arc::new(AtomicU8::new(PENDING)),
                step: 0,
            })
            .collect();
        ReadbackRing {
            slots,
            in_flight: VecDeque::new(),
            free: (0..count).rev().collect(),
        }
    }

    /// GPU memory of the staging buffers, bytes.
    pub fn memory_bytes(&self) -> u64 {
        self.slots.iter().map(|s| s.buffer.size()).sum()
    }

    /// Whether a staging buffer is free.
    pub fn has_free(&self) -> bool {
        !self.free.is_empty()
    }

    /// Whether copies are still on their way.
    pub fn is_busy(&self) -> bool {
        !self.in_flight.is_empty()
    }

    /// Records a copy of `src` (whole) into a free staging buffer; its index, or `None`
    /// when all are in flight.
    pub fn record_copy(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        src: &wgpu::Buffer,
    ) -> Option<usize> {
        let k = self.free.pop()?;
        let dst = &self.slots[k].buffer;
        encoder.copy_buffer_to_buffer(src, 0, dst, 0, src.size().min(dst.size()));
        Some(k)
    }

    /// Maps staging buffer `k` (after the submission that fills it), tagged with `step`.
    pub fn map(&mut self, k: usize, step: u64) {
        let s = &mut self.slots[k];
        s.step = step;
        s.status.store(PENDING, Ordering::Release);
        let flag = s.status.clone();
        s.buffer.map_async(wgpu::MapMode::Read, .., move |r| {
            flag.store(if r.is_ok() { MAPPED } else { FAILED }, Ordering::Release);
        });
        self.in_flight.push_back(k);
    }

    /// Hands every finished buffer, oldest first, to `take(step, values)` and frees it;
    /// with `block`, waits for the oldest one in flight first.
    pub fn collect(
        &mut self,
        ctx: &GpuContext,
        block: bool,
        mut take: impl FnMut(u64, &[f32]),
    ) -> Result<()> {
        if block && let Some(&k) = self.in_flight.front() {
            wait_mapped(ctx, &self.slots[k].status, "a sample buffer")?;
        } else {
            ctx.device
                .poll(wgpu::PollType::Poll)
                .map_err(|e| Error::Gpu(format!("waiting for the GPU: {e}")))?;
        }
        while let Some(&k) = self.in_flight.front() {
            match self.slots[k].status.load(Ordering::Acquire) {
                PENDING => break,
                FAILED => {
                    self.in_flight.pop_front();
                    self.free.push(k);
                    return Err(Error::Gpu("mapping a sample buffer failed".into()));
                }
                _ => {}
            }
            self.in_flight.pop_front();
            let s = &self.slots[k];
            let values: Vec<f32> = {
                let view = s
                    .buffer
                    .get_mapped_range(..)
                    .map_err(|e| Error::Gpu(format!("reading a sample: {e}")))?;
                bytemuck::cast_slice::<u8, f32>(&view).to_vec()
            };
            s.buffer.unmap();
            self.free.push(k);
            take(s.step, &values);
        }
        ctx.take_error()
    }
}

/// How long a blocking read waits for a map's callback after the GPU has finished, s.
const MAP_CALLBACK_TIMEOUT_S: f64 = 60.0;

/// Waits until the map whose callback sets `status` has finished: Ok when it mapped, an
/// error naming `what` when it failed or its callback never came.
///
/// Polling until the GPU is idle is not enough where several threads share the device (the
/// tests do): another thread's poll may have taken this map's callback off the device's
/// list and not yet called it when this thread's poll returns, so the status is checked
/// again, with short sleeps, until the callback has run.
pub(crate) fn wait_mapped(ctx: &GpuContext, status: &AtomicU8, what: &str) -> Result<()> {
    let start = std::time::Instant::now();
    loop {
        ctx.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("reading back {what}: {e}")))?;
        match status.load(Ordering::Acquire) {
            MAPPED => return Ok(()),
            FAILED => {
                return Err(Error::Gpu(format!("reading back {what}: the map failed")));
            }
            _ if start.elapsed().as_secs_f64() > MAP_CALLBACK_TIMEOUT_S => {
                return Err(Error::Gpu(format!(
                    "reading back {what}: the map did not finish within {MAP_CALLBACK_TIMEOUT_S} s"
                )));
            }
            _ => std::thread::sleep(std::time::Duration::from_micros(200)),
        }
    }
}

/// Blocking copy of the first `bytes` bytes of `src` (rounded up to whole words); an error
/// when the copy or the map fails.
pub fn read_buffer(ctx: &GpuContext, src: &wgpu::Buffer, bytes: usize) -> Result<Vec<u8>> {
    let bytes = ((bytes.max(4) as u64).div_ceil(4) * 4).min(src.size());
    let dst = ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("state readback"),
        size: bytes,
        usage: U::MAP_READ | U::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("state readback"),
        });
    enc.copy_buffer_to_buffer(src, 0, &dst, 0, bytes);
    ctx.queue.submit([enc.finish()]);
    let status = Arc::new(AtomicU8::new(PENDING));
    let flag = status.clone();
    dst.map_async(wgpu::MapMode::Read, .., move |r| {
        flag.store(if r.is_ok() { MAPPED } else { FAILED }, Ordering::Release);
    });
    wait_mapped(ctx, &status, &format!("a state buffer of {bytes} bytes"))?;
    ctx.take_error()?;
    let out = dst
        .get_mapped_range(..)
        .map_err(|e| Error::Gpu(format!("reading back a state buffer: {e}")))?
        .to_vec();
    dst.unmap();
    Ok(out)
}
