//! Compute pipelines, specialised and cached. A kernel's WGSL file does not define its tile
//! sizes, fused-op switches or uniform parameters: the Rust wrapper owns them and prepends them
//! as WGSL `const` declarations and a `struct Params` written from the Rust parameter type
//! ([`KernelParams`]), so the dispatch geometry computed in Rust, the shader's tiling and the
//! uniform's field order come from one definition each and cannot drift. The cache key is
//! (shader, entry point, constants).

use std::marker::PhantomData;
use std::sync::Arc;

use crate::error::Result;
use crate::gpu::context::Context;

/// One `.wgsl` file under `shaders/` (after a file of functions it shares, where it has one).
#[derive(Debug)]
pub struct Shader {
    pub name: &'static str,
    pub source: &'static str,
}

/// How a storage binding is used. Binding 0 is always the kernel's uniform parameters; each
/// kernel lists its storage bindings as (binding number, use), matching its WGSL declarations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Binding {
    Read,
    ReadWrite,
}

/// A kernel's uniform parameters (binding 0): a `#[repr(C)]` struct of `u32` fields declared
/// with [`kernel_params!`](crate::kernel_params), which writes the WGSL `struct Params` from the
/// same field list. A field added, removed or reordered in Rust changes the shader with it.
pub trait KernelParams: bytemuck::Pod {
    /// `struct Params { ... }` in WGSL, the fields in declaration order.
    const WGSL: &'static str;
}

/// Declare a kernel's uniform parameters once: the Rust struct (`#[repr(C)]`, `Pod`) and, as
/// [`KernelParams::WGSL`], the WGSL struct the shader reads as `p`.
#[macro_export]
macro_rules! kernel_params {
    ($(#[$meta:meta])* $vis:vis struct $name:ident { $($(#[$fmeta:meta])* $field:ident),+ $(,)? }) => {
        $(#[$meta])*
        #[repr(C)]
        #[derive(Debug, Clone, Copy, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
        $vis struct $name { $($(#[$fmeta])* pub $field: u32),+ }
        impl $crate::gpu::KernelParams for $name {
            const WGSL: &'static str =
                concat!("struct Params {\n", $("    ", stringify!($field), ": u32,\n",)+ "}\n");
        }
    };
}

/// A value of a specialisation constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Const {
    U32(u32),
    Bool(bool),
}

/// Everything that identifies one compiled pipeline, typed by its uniform parameters `P`: a
/// dispatch must pass a `P`.
#[derive(Debug)]
pub struct KernelSpec<P: KernelParams> {
    pub shader: &'static Shader,
    pub entry: &'static str,
    pub consts: Vec<(&'static str, Const)>,
    pub bindings: &'static [(u32, Binding)],
    params: PhantomData<P>,
}

impl<P: KernelParams> Clone for KernelSpec<P> {
    fn clone(&self) -> Self {
        KernelSpec {
            consts: self.consts.clone(),
            ..*self
        }
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct PipelineKey {
    shader: &'static str,
    entry: &'static str,
    consts: Vec<(&'static str, Const)>,
}

impl<P: KernelParams> KernelSpec<P> {
    pub fn new(
        shader: &'static Shader,
        entry: &'static str,
        bindings: &'static [(u32, Binding)],
    ) -> Self {
        KernelSpec {
            shader,
            entry,
            consts: Vec::new(),
            bindings,
            params: PhantomData,
        }
    }
    pub fn with_u32(mut self, name: &'static str, v: u32) -> Self {
        self.consts.push((name, Const::U32(v)));
        self
    }
    pub fn with_bool(mut self, name: &'static str, v: bool) -> Self {
        self.consts.push((name, Const::Bool(v)));
        self
    }

    /// The shader source with the constants and the parameter struct prepended.
    pub fn source(&self) -> String {
        let mut s = String::new();
        for (name, v) in &self.consts {
            match v {
                Const::U32(x) => s.push_str(&format!("const {name}: u32 = {x}u;\n")),
                Const::Bool(b) => s.push_str(&format!("const {name}: bool = {b};\n")),
            }
        }
        s.push_str(P::WGSL);
        s.push_str(self.shader.source);
        s
    }

    pub(crate) fn key(&self) -> PipelineKey {
        PipelineKey {
            shader: self.shader.name,
            entry: self.entry,
            consts: self.consts.clone(),
        }
    }
}

/// A compiled pipeline and its storage buffers' bind group layout (group 0; the parameters are
/// group 1, the context's `params_layout`, at a dynamic offset into a parameter block).
#[derive(Debug)]
pub struct Kernel {
    pub(crate) pipeline: wgpu::ComputePipeline,
    pub(crate) layout: wgpu::BindGroupLayout,
    /// Distinguishes kernels in the bind group cache.
    pub(crate) id: u64,
    /// `shader::entry`, for profiles (native only).
    #[cfg_attr(target_arch = "wasm32", allow(dead_code))]
    pub(crate) name: String,
}

impl Context {
    /// The pipeline for `spec`, compiled on first use and cached after.
    pub fn pipeline<P: KernelParams>(&self, spec: &KernelSpec<P>) -> Result<Arc<Kernel>> {
        let key = spec.key();
        if let Some(p) = self.pipelines.lock().unwrap().get(&key) {
            return Ok(p.clone());
        }
        // Native: catch a compile error here, naming the kernel. In a browser the scope cannot
        // be awaited from this synchronous call; errors surface at submit instead.
        #[cfg(not(target_arch = "wasm32"))]
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(spec.shader.name),
                source: wgpu::ShaderSource::Wgsl(spec.source().into()),
            });
        // The storage buffers are group 0; the parameters are group 1, every kernel's in the
        // context's one layout (`Context::params_layout`), so that a recorder's parameter
        // block binds the same way for all of them.
        let mut entries = Vec::new();
        for &(binding, b) in spec.bindings {
            entries.push(wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Storage {
                        read_only: b == Binding::Read,
                    },
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            });
        }
        let bgl = self
            .device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some(spec.entry),
                entries: &entries,
            });
        let layout = self
            .device
            .create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some(spec.entry),
                bind_group_layouts: &[Some(&bgl), Some(&self.params_layout)],
                immediate_size: 0,
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(spec.entry),
                layout: Some(&layout),
                module: &module,
                entry_point: Some(spec.entry),
                compilation_options: Default::default(),
                cache: None,
            });
        #[cfg(not(target_arch = "wasm32"))]
        if let Some(err) = pollster::block_on(scope.pop()) {
            return Err(crate::error::Error::Gpu(format!(
                "compiling {}::{} failed: {err}",
                spec.shader.name, spec.entry
            )));
        }
        let kernel = Arc::new(Kernel {
            pipeline,
            layout: bgl,
            id: crate::gpu::tensor::next_id(),
            name: format!("{}::{}", spec.shader.name, spec.entry),
        });
        // Another thread may have compiled the same spec meanwhile; keep the first.
        let mut cache = self.pipelines.lock().unwrap();
        Ok(cache.entry(key).or_insert(kernel).clone())
    }

    /// Number of distinct pipelines compiled so far.
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.lock().unwrap().len()
    }
}
