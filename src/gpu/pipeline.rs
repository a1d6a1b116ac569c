//! Compute pipelines, specialised and cached. A kernel's WGSL file does not define its tile
//! sizes or fused-op switches: the Rust wrapper owns them and prepends them as WGSL `const`
//! declarations, so the dispatch geometry computed in Rust and the shader's tiling come from the
//! same numbers and cannot drift. The cache key is (shader, entry point, constants).

use std::sync::Arc;

use crate::error::Result;
use crate::gpu::context::Context;

/// One `.wgsl` file under `shaders/`.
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

/// A value of a specialisation constant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Const {
    U32(u32),
    Bool(bool),
}

/// Everything that identifies one compiled pipeline.
#[derive(Debug, Clone)]
pub struct KernelSpec {
    pub shader: &'static Shader,
    pub entry: &'static str,
    pub consts: Vec<(&'static str, Const)>,
    pub bindings: &'static [(u32, Binding)],
}

#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub(crate) struct PipelineKey {
    shader: &'static str,
    entry: &'static str,
    consts: Vec<(&'static str, Const)>,
}

impl KernelSpec {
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

    /// The shader source with the constants prepended.
    pub fn source(&self) -> String {
        let mut s = String::new();
        for (name, v) in &self.consts {
            match v {
                Const::U32(x) => s.push_str(&format!("const {name}: u32 = {x}u;\n")),
                Const::Bool(b) => s.push_str(&format!("const {name}: bool = {b};\n")),
            }
        }
        s.push_str(self.shader.source);
        s
    }

    fn key(&self) -> PipelineKey {
        PipelineKey {
            shader: self.shader.name,
            entry: self.entry,
            consts: self.consts.clone(),
        }
    }
}

impl Context {
    /// The pipeline for `spec`, compiled on first use and cached after.
    pub fn pipeline(&self, spec: &KernelSpec) -> Result<Arc<wgpu::ComputePipeline>> {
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
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        }];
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
                bind_group_layouts: &[Some(&bgl)],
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
        let pipeline = Arc::new(pipeline);
        self.pipelines.lock().unwrap().insert(key, pipeline.clone());
        Ok(pipeline)
    }

    /// Number of distinct pipelines compiled so far.
    pub fn pipeline_count(&self) -> usize {
        self.pipelines.lock().unwrap().len()
    }
}
