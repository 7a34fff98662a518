//! Typed GPU buffers that carry their element type, length and usage.

use std::marker::PhantomData;

use bytemuck::Pod;
use wgpu::util::DeviceExt;

/// A GPU buffer of `len` elements of `T` (at least one element is allocated: wgpu cannot
/// bind empty buffers).
#[derive(Debug)]
pub struct GpuBuffer<T: Pod> {
    buffer: wgpu::Buffer,
    len: usize,
    usage: wgpu::BufferUsages,
    _t: PhantomData<T>,
}

impl<T: Pod> GpuBuffer<T> {
    /// A zeroed buffer of `len` elements.
    pub fn zeroed(
        device: &wgpu::Device,
        label: &str,
        len: usize,
        usage: wgpu::BufferUsages,
    ) -> Self {
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: (len.max(1) * std::mem::size_of::<T>()) as u64,
            usage,
            mapped_at_creation: false,
        });
        GpuBuffer {
            buffer,
            len,
            usage,
            _t: PhantomData,
        }
    }

    /// A buffer holding `data` (one zero element when `data` is empty).
    pub fn from_slice(
        device: &wgpu::Device,
        label: &str,
        data: &[T],
        usage: wgpu::BufferUsages,
    ) -> Self {
        let zero = [T::zeroed()];
        let contents = if data.is_empty() { &zero[..] } else { data };
        let buffer = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(contents),
            usage,
        });
        GpuBuffer {
            buffer,
            len: data.len(),
            usage,
            _t: PhantomData,
        }
    }

    /// Overwrites elements from `first` on (queued; lands before the next submission).
    pub fn write(&self, queue: &wgpu::Queue, first: usize, data: &[T]) {
        assert!(
            first + data.len() <= self.len.max(1),
            "write past the end of a GPU buffer"
        );
        queue.write_buffer(
            &self.buffer,
            (first * std::mem::size_of::<T>()) as u64,
            bytemuck::cast_slice(data),
        );
    }

    /// The wgpu buffer.
    pub fn raw(&self) -> &wgpu::Buffer {
        &self.buffer
    }

    /// Number of elements (0 for a placeholder).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the buffer holds no elements.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Allocated size, bytes.
    pub fn size_bytes(&self) -> u64 {
        self.buffer.size()
    }

    /// The usages it was created with.
    pub fn usage(&self) -> wgpu::BufferUsages {
        self.usage
    }
}
