//! The adapter and device: found once, described, and its uncaptured errors collected.

use std::sync::{Arc, Mutex, OnceLock};

use super::pipelines::GpuPipelines;

use crate::error::{Error, Result};

/// An open device and its queue, with what was chosen and why.
pub struct GpuContext {
    /// The instance the adapter came from (a window's surface must come from it too).
    pub instance: wgpu::Instance,
    /// The adapter (a window's surface configuration asks it).
    pub adapter: wgpu::Adapter,
    /// The wgpu device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter chosen.
    pub info: wgpu::AdapterInfo,
    /// The device's limits (the adapter's own: everything it offers is requested).
    pub limits: wgpu::Limits,
    errors: Arc<Mutex<Vec<String>>>,
    /// The compute pipelines, compiled on first use and shared by every stepper on this
    /// device.
    pipelines: OnceLock<Arc<GpuPipelines>>,
}

impl std::fmt::Debug for GpuContext {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GpuContext({})", self.describe())
    }
}

impl GpuContext {
    /// Finds an adapter and opens a device. `WGPU_BACKEND` (e.g. `vulkan`, `metal`, `dx12`,
    /// `gl`) restricts the backends searched; `WGPU_ADAPTER_NAME` picks the first adapter
    /// whose name contains it (case-insensitive). Without a name, a discrete GPU is
    /// preferred over an integrated, virtual or software one. Fails with
    /// [`Error::NoAdapter`] listing what was found when nothing matches.
    pub fn new() -> Result<GpuContext> {
        GpuContext::with_display(None)
    }

    /// As [`GpuContext::new`], for an instance that will also present to windows of
    /// `display` (a windowing system's display handle).
    pub fn with_display(
        display: Option<Box<dyn wgpu::wgt::WgpuHasDisplayHandle>>,
    ) -> Result<GpuContext> {
        let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all());
        if let Ok(v) = std::env::var("WGPU_BACKEND")
            && !v.trim().is_empty()
            && backends.is_empty()
        {
            return Err(Error::NoAdapter(format!(
                "WGPU_BACKEND={v:?} names no backend wgpu knows: use vulkan, metal, dx12 or \
                 gl (or a comma-separated list of them), or unset it to search them all"
            )));
        }
        let mut desc = match display {
            Some(d) => wgpu::InstanceDescriptor::new_with_display_handle(d),
            None => wgpu::InstanceDescriptor::new_without_display_handle(),
        };
        desc.backends = backends;
        // wgpu's check of indirect dispatch arguments runs a compute dispatch of its own
        // before every indirect one; the only indirect arguments here are the gated
        // solve's, which its kernels copy from the host's own dispatch sizes (checked
        // against the adapter's limits) or zero.
        desc.flags
            .remove(wgpu::InstanceFlags::VALIDATION_INDIRECT_CALL);
        let instance = wgpu::Instance::new(desc);
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        let wanted = std::env::var("WGPU_ADAPTER_NAME")
            .ok()
            .filter(|s| !s.is_empty());
        let found: Vec<String> = adapters
            .iter()
            .map(|a| {
                let i = a.get_info();
                format!("{} ({:?})", i.name, i.backend)
            })
            .collect();
        let rank = |t: wgpu::DeviceType| match t {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu => 2,
            wgpu::DeviceType::Cpu => 3,
            wgpu::DeviceType::Other => 4,
        };
        let adapter = match &wanted {
            Some(name) => {
                let lower = name.to_lowercase();
                adapters
                    .into_iter()
                    .find(|a| a.get_info().name.to_lowercase().contains(&lower))
                    .ok_or_else(|| {
                        Error::NoAdapter(format!(
                            "WGPU_ADAPTER_NAME={name:?} matches none of the adapters found: {}",
                            list(&found)
                        ))
                    })?
            }
            None => adapters
                .into_iter()
                .min_by_key(|a| rank(a.get_info().device_type))
                .ok_or_else(|| {
                    Error::NoAdapter(format!(
                        "no adapter found for backends {backends:?} (on Linux without a GPU, \
                         install Mesa's lavapipe: apt-get install mesa-vulkan-drivers)"
                    ))
                })?,
        };
        let info = adapter.get_info();
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rheotouch device"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| Error::NoAdapter(format!("{} refused a device: {e}", info.name)))?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock() {
                v.push(e.to_string());
            }
        }));
        Ok(GpuContext {
            instance,
            adapter,
            device,
            queue,
            info,
            limits,
            errors,
            pipelines: OnceLock::new(),
        })
    }

    /// `name (backend, driver driver_info)`.
    pub fn describe(&self) -> String {
        let i = &self.info;
        format!(
            "{} ({:?}, {} {})",
            i.name, i.backend, i.driver, i.driver_info
        )
        .trim_end()
        .to_string()
    }

    /// The compute pipelines for this device, compiled once (the first call) and shared.
    pub fn pipelines(&self) -> Result<Arc<GpuPipelines>> {
        if let Some(p) = self.pipelines.get() {
            return Ok(p.clone());
        }
        let built = Arc::new(GpuPipelines::new(self)?);
        // Two threads may race to build them; both get the one stored first.
        Ok(self.pipelines.get_or_init(|| built).clone())
    }

    /// The first GPU error reported since the last call, if any.
    pub fn take_error(&self) -> Result<()> {
        let mut v = self
            .errors
            .lock()
            .map_err(|_| Error::Gpu("error log poisoned".into()))?;
        if v.is_empty() {
            Ok(())
        } else {
            let all = v.join("; ");
            v.clear();
            Err(Error::Gpu(all))
        }
    }
}

fn list(v: &[String]) -> String {
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}
