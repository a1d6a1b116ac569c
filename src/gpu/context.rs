//! Adapter selection and the device. A hardware adapter is preferred; the software adapter
//! (lavapipe/llvmpipe, WARP, SwiftShader) is the fallback, so the engine runs everywhere.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use crate::error::{Error, Result};
use crate::gpu::params::{new_params_layout, ParamBlock};
use crate::gpu::pipeline::{Kernel, PipelineKey};
use crate::gpu::recorder::BindGroupCache;

/// How the user wants the adapter chosen. Empty fields mean "pick the best one".
#[derive(Debug, Clone, Default)]
pub struct ContextOptions {
    /// Case-insensitive substring of the adapter name (`--adapter`, `MRGNET_ADAPTER`).
    pub adapter: Option<String>,
    /// One backend name: vulkan, gl, metal, dx12 (`--backend`, `MRGNET_BACKEND`).
    pub backend: Option<String>,
    /// Lower the storage-binding limit below the adapter's (tests use it to reach the limit
    /// without allocating hundreds of MiB).
    pub max_storage_binding: Option<u64>,
    /// The kernel family, `gpu` or `cpu` (`MRGNET_KERNELS`); unset, the adapter's
    /// ([`KernelFamily::for_adapter`]).
    pub kernels: Option<String>,
}

/// `MRGNET_KERNELS`: force a kernel family.
pub const KERNELS_ENV: &str = "MRGNET_KERNELS";

/// Which family of kernels the GEMM-shaped work (linear, 1-D convolution) takes: `Gpu`, tiled
/// through workgroup memory with barriers, for GPUs; `Cpu`, register-blocked with no workgroup
/// memory or barrier, for software adapters, which run a workgroup as SIMD lanes on one CPU
/// thread (docs/performance.md, "Why a software adapter wants other kernels").
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelFamily {
    Gpu,
    Cpu,
}

impl KernelFamily {
    pub fn parse(name: &str) -> Result<Self> {
        match name.trim().to_ascii_lowercase().as_str() {
            "gpu" => Ok(KernelFamily::Gpu),
            "cpu" => Ok(KernelFamily::Cpu),
            other => Err(Error::usage(format!(
                "{KERNELS_ENV} '{}': gpu or cpu",
                crate::error::shown(other)
            ))),
        }
    }

    /// The family an adapter wants: `Cpu` for a software adapter (its device type, or a
    /// browser's SwiftShader, which may report another type but names itself), else `Gpu`.
    pub fn for_adapter(info: &wgpu::AdapterInfo) -> Self {
        let named = [&info.name, &info.driver, &info.driver_info]
            .iter()
            .any(|s| s.to_ascii_lowercase().contains("swiftshader"));
        let software = info.device_type == wgpu::DeviceType::Cpu || named;
        if software {
            KernelFamily::Cpu
        } else {
            KernelFamily::Gpu
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            KernelFamily::Gpu => "gpu",
            KernelFamily::Cpu => "cpu",
        }
    }
}

impl ContextOptions {
    /// Options from `MRGNET_ADAPTER`, `MRGNET_BACKEND` and `MRGNET_KERNELS`; empty values
    /// count as unset.
    pub fn from_env() -> Self {
        let get = |k: &str| std::env::var(k).ok().filter(|v| !v.trim().is_empty());
        ContextOptions {
            adapter: get("MRGNET_ADAPTER"),
            backend: get("MRGNET_BACKEND"),
            max_storage_binding: None,
            kernels: get(KERNELS_ENV),
        }
    }
}

/// Parse a backend name as the CLI and the environment spell it.
pub fn parse_backend(name: &str) -> Result<wgpu::Backends> {
    match name.trim().to_ascii_lowercase().as_str() {
        "vulkan" | "vk" => Ok(wgpu::Backends::VULKAN),
        "gl" | "gles" | "opengl" => Ok(wgpu::Backends::GL),
        "metal" => Ok(wgpu::Backends::METAL),
        "dx12" | "d3d12" => Ok(wgpu::Backends::DX12),
        other => Err(Error::UnknownBackend(other.to_string())),
    }
}

/// "vulkan, gl, metal, dx12": backends as the CLI spells them, for messages.
pub fn backend_names(b: wgpu::Backends) -> String {
    let names = [
        (wgpu::Backends::VULKAN, "vulkan"),
        (wgpu::Backends::GL, "gl"),
        (wgpu::Backends::METAL, "metal"),
        (wgpu::Backends::DX12, "dx12"),
        (wgpu::Backends::BROWSER_WEBGPU, "browser WebGPU"),
    ];
    let found: Vec<&str> = names
        .iter()
        .filter(|(flag, _)| b.contains(*flag))
        .map(|(_, n)| *n)
        .collect();
    if found.is_empty() {
        "none".into()
    } else {
        found.join(", ")
    }
}

/// What `mrgnet info` prints about one adapter.
#[derive(Debug, Clone)]
pub struct AdapterSummary {
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
}

impl AdapterSummary {
    /// "name (backend, device type)": how adapters are listed in messages.
    pub fn label(&self) -> String {
        // Browsers may hide the adapter's name.
        let name = if self.info.name.is_empty() {
            "unnamed adapter"
        } else {
            self.info.name.as_str()
        };
        format!(
            "{name} ({:?}, {:?})",
            self.info.backend, self.info.device_type
        )
    }
}

/// Counters that do not depend on machine noise: what an inference asked of the GPU.
#[derive(Debug, Default)]
pub struct Counters {
    pub dispatches: AtomicU64,
    pub submits: AtomicU64,
    pub bytes_uploaded: AtomicU64,
    pub bytes_read_back: AtomicU64,
    pub read_backs: AtomicU64,
    pub flops: AtomicU64,
    /// Work including what tiling pads (GEMM tiles past the matrix edge).
    pub flops_executed: AtomicU64,
    /// GPU buffers (tensors, parameter blocks, read-back staging) and bind groups created: a
    /// repeated inference of one shape creates none.
    pub buffers_created: AtomicU64,
    pub bind_groups_created: AtomicU64,
    /// Bytes of tensors alive now, and the most alive at once since the last `reset_peak`.
    pub live_bytes: Arc<AtomicU64>,
    pub peak_bytes: Arc<AtomicU64>,
}

/// A snapshot of [`Counters`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CounterSnapshot {
    pub dispatches: u64,
    pub submits: u64,
    pub bytes_uploaded: u64,
    pub bytes_read_back: u64,
    pub read_backs: u64,
    pub flops: u64,
    pub flops_executed: u64,
    pub buffers_created: u64,
    pub bind_groups_created: u64,
    pub peak_bytes: u64,
}

impl Counters {
    pub fn snapshot(&self) -> CounterSnapshot {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        CounterSnapshot {
            dispatches: g(&self.dispatches),
            submits: g(&self.submits),
            bytes_uploaded: g(&self.bytes_uploaded),
            bytes_read_back: g(&self.bytes_read_back),
            read_backs: g(&self.read_backs),
            flops: g(&self.flops),
            flops_executed: g(&self.flops_executed),
            buffers_created: g(&self.buffers_created),
            bind_groups_created: g(&self.bind_groups_created),
            peak_bytes: self.peak_bytes.load(Ordering::Relaxed),
        }
    }
    pub(crate) fn add(a: &AtomicU64, v: u64) {
        a.fetch_add(v, Ordering::Relaxed);
    }

    /// Start a new peak-memory measurement from what is alive now.
    pub fn reset_peak(&self) {
        self.peak_bytes
            .store(self.live_bytes.load(Ordering::Relaxed), Ordering::Relaxed);
    }
}

impl CounterSnapshot {
    /// What happened between `earlier` and `self`.
    pub fn since(&self, earlier: &CounterSnapshot) -> CounterSnapshot {
        CounterSnapshot {
            dispatches: self.dispatches - earlier.dispatches,
            submits: self.submits - earlier.submits,
            bytes_uploaded: self.bytes_uploaded - earlier.bytes_uploaded,
            bytes_read_back: self.bytes_read_back - earlier.bytes_read_back,
            read_backs: self.read_backs - earlier.read_backs,
            flops: self.flops - earlier.flops,
            flops_executed: self.flops_executed - earlier.flops_executed,
            buffers_created: self.buffers_created - earlier.buffers_created,
            bind_groups_created: self.bind_groups_created - earlier.bind_groups_created,
            peak_bytes: self.peak_bytes,
        }
    }
}

/// A device: a cheap, cloned handle. Sessions over clones of one context share its device, its
/// queue, its pipeline cache and its counters (`compare`'s models, the web page's offline and
/// live models), as a model server would hold one device for many models.
#[derive(Clone)]
pub struct Context(Arc<Device>);

impl std::ops::Deref for Context {
    type Target = Device;
    fn deref(&self) -> &Device {
        &self.0
    }
}

/// Devices this process has created, for the checks that models share one.
static DEVICES_CREATED: AtomicU64 = AtomicU64::new(0);

/// How many devices (`Context::new`) this process has created.
pub fn devices_created() -> u64 {
    DEVICES_CREATED.load(Ordering::Relaxed)
}

/// What a [`Context`] holds: the device, its queue, and the caches that live as long as it does.
pub struct Device {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub adapter: AdapterSummary,
    /// Limits of the created device (may be lower than the adapter's, see [`ContextOptions`]).
    pub limits: wgpu::Limits,
    /// Why this adapter was taken, in one sentence, for the log.
    pub selection: String,
    /// The kernels the GEMM-shaped work takes on this adapter.
    pub kernels: KernelFamily,
    pub counters: Counters,
    pub(crate) pipelines: Mutex<HashMap<PipelineKey, Arc<Kernel>>>,
    /// Parameter blocks not in use: a recorder leases one from encoding to its submit (see
    /// `gpu::recorder`), so recorders on other threads take others meanwhile.
    pub(crate) params: Mutex<Vec<ParamBlock>>,
    /// The layout of every kernel's parameters (bind group 1: one uniform at a dynamic offset).
    pub(crate) params_layout: wgpu::BindGroupLayout,
    pub(crate) bind_groups: Mutex<BindGroupCache>,
    /// Read-back buffers not in use, reused by the next read-back that fits.
    pub(crate) staging: Mutex<Vec<wgpu::Buffer>>,
    /// Errors that escaped every error scope (wgpu's default would panic).
    pub(crate) uncaptured: Arc<Mutex<Vec<String>>>,
    /// Bound in place of an optional input a specialisation does not read (no bias, no
    /// residual, no initial state): layouts stay fixed per kernel.
    pub(crate) unused: std::sync::OnceLock<crate::gpu::Tensor>,
    /// Per-kernel times while profiling (`Context::start_profile`).
    pub(crate) profile: crate::gpu::profile::Profile,
}

fn rank(t: wgpu::DeviceType) -> u8 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    }
}

// Vulkan/Metal/DX12 before GL: GL lacks some compute limits and is slower to validate.
fn backend_rank(b: wgpu::Backend) -> u8 {
    match b {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        wgpu::Backend::BrowserWebGpu => 0,
        _ => 1,
    }
}

fn instance_for(backends: wgpu::Backends) -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    wgpu::Instance::new(desc)
}

fn requested_backends(opts: &ContextOptions) -> Result<wgpu::Backends> {
    match &opts.backend {
        Some(name) => parse_backend(name),
        None => Ok(wgpu::Backends::all()),
    }
}

/// The adapters the requested backends offer, best first (discrete, integrated, virtual,
/// other, CPU; Vulkan/Metal/DX12 before GL).
async fn ranked_adapters(opts: &ContextOptions) -> Result<(wgpu::Backends, Vec<wgpu::Adapter>)> {
    let backends = requested_backends(opts)?;
    let mut adapters = instance_for(backends).enumerate_adapters(backends).await;
    adapters.sort_by_key(|a| {
        let i = a.get_info();
        (rank(i.device_type), backend_rank(i.backend))
    });
    Ok((backends, adapters))
}

/// Every adapter the requested backends offer, best first.
#[cfg(not(target_arch = "wasm32"))]
pub fn list_adapters(opts: &ContextOptions) -> Result<Vec<AdapterSummary>> {
    let (_, adapters) = pollster::block_on(ranked_adapters(opts))?;
    Ok(adapters
        .iter()
        .map(|a| AdapterSummary {
            info: a.get_info(),
            limits: a.limits(),
        })
        .collect())
}

impl Context {
    /// Pick an adapter as `opts` says and create the device (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn new(opts: &ContextOptions) -> Result<Context> {
        pollster::block_on(Self::new_async(opts))
    }

    /// Pick an adapter as `opts` says and create the device; in a browser this is the only way.
    pub async fn new_async(opts: &ContextOptions) -> Result<Context> {
        let (backends, mut adapters) = ranked_adapters(opts).await?;
        if adapters.is_empty() {
            return Err(Error::NoAdapter {
                backends: backend_names(backends),
            });
        }
        let (adapter, selection) = match &opts.adapter {
            Some(wanted) => {
                let needle = wanted.to_lowercase();
                let pos = adapters
                    .iter()
                    .position(|a| a.get_info().name.to_lowercase().contains(&needle));
                match pos {
                    Some(i) => {
                        let a = adapters.swap_remove(i);
                        let why = format!("it matches the requested name '{wanted}'");
                        (a, why)
                    }
                    None => {
                        let found = adapters
                            .iter()
                            .map(|a| {
                                AdapterSummary {
                                    info: a.get_info(),
                                    limits: a.limits(),
                                }
                                .label()
                            })
                            .collect();
                        return Err(Error::AdapterNotFound {
                            wanted: wanted.clone(),
                            found,
                        });
                    }
                }
            }
            None => {
                let a = adapters.remove(0);
                let t = a.get_info().device_type;
                let why = if t == wgpu::DeviceType::Cpu {
                    "no hardware GPU adapter was found, so the software adapter is used (slow)"
                        .to_string()
                } else {
                    format!("it is the best hardware adapter found ({t:?})")
                };
                (a, why)
            }
        };
        Self::from_adapter(adapter, selection, opts).await
    }

    async fn from_adapter(
        adapter: wgpu::Adapter,
        selection: String,
        opts: &ContextOptions,
    ) -> Result<Context> {
        let summary = AdapterSummary {
            info: adapter.get_info(),
            limits: adapter.limits(),
        };
        let kernels = match &opts.kernels {
            Some(name) => KernelFamily::parse(name)?,
            None => KernelFamily::for_adapter(&summary.info),
        };
        let mut limits = summary.limits.clone();
        if let Some(cap) = opts.max_storage_binding {
            limits.max_storage_buffer_binding_size =
                limits.max_storage_buffer_binding_size.min(cap);
        }
        let desc = wgpu::DeviceDescriptor {
            label: Some("mrgnet"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::disabled(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        };
        let (device, queue) = adapter
            .request_device(&desc)
            .await
            .map_err(|e| Error::RequestDevice(e.to_string()))?;
        let uncaptured = Arc::new(Mutex::new(Vec::new()));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().unwrap().push(e.to_string());
        }));
        DEVICES_CREATED.fetch_add(1, Ordering::Relaxed);
        let params_layout = new_params_layout(&device);
        Ok(Context(Arc::new(Device {
            device,
            queue,
            adapter: summary,
            limits,
            selection,
            kernels,
            counters: Counters::default(),
            pipelines: Mutex::new(HashMap::new()),
            params: Mutex::new(Vec::new()),
            params_layout,
            bind_groups: Mutex::new(BindGroupCache::default()),
            staging: Mutex::new(Vec::new()),
            uncaptured,
            unused: std::sync::OnceLock::new(),
            profile: Default::default(),
        })))
    }

    /// "Using adapter X (backend, type): reason; F kernels" for the log.
    pub fn describe(&self) -> String {
        format!(
            "using adapter {}: {}; {} kernels",
            self.adapter.label(),
            self.selection,
            self.kernels.name()
        )
    }

    /// A one-element tensor to bind where a kernel's optional input is switched off.
    pub(crate) fn unused(&self) -> &crate::gpu::Tensor {
        self.unused.get_or_init(|| {
            self.zeros("unused", &[4])
                .expect("a 16-byte buffer always fits")
        })
    }

    /// Fail with the first error wgpu reported outside an error scope, if any.
    pub(crate) fn take_uncaptured(&self) -> Result<()> {
        let mut errs = self.uncaptured.lock().unwrap();
        if errs.is_empty() {
            Ok(())
        } else {
            Err(Error::Gpu(errs.drain(..).collect::<Vec<_>>().join("; ")))
        }
    }
}
