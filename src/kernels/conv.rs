//! Convolution as an implicit GEMM (`shaders/conv.wgsl`): 2-D NCHW for ResNet-18 (any kernel,
//! stride, padding, dilation; fused bias, residual add and ReLU) and 1-D over time for the
//! TCNs ('same' or causal padding), which is the 2-D kernel with H = 1.

use super::{cpu_block, dim, expect, f32_dims, gemm_tile, k_ranges, CONV};
use crate::error::{Error, Result};
use crate::gpu::context::KernelFamily;
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/conv.wgsl`'s parameters: input, output and kernel sizes, stride, top/left
    /// padding, dilation, and the part `k_begin..k_end` of K = Cin x KH x KW that this
    /// dispatch sums.
    pub struct ConvParams {
        batch, cin, h, w, cout, oh, ow, kh, kw, sh, sw, ph, pw, dh, dw, k_begin, k_end,
    }
}

/// What `conv_cpu`'s 8 x 2 workgroup of 16 x 16 blocks covers: channels, positions of a row.
const CPU_CHANNELS: usize = 2 * cpu_block::B;
const CPU_POSITIONS: usize = 8 * cpu_block::B;

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (3, Binding::Read),
    (4, Binding::Read),
    (5, Binding::ReadWrite),
];

/// Every size of one convolution. `pad` is the top/left padding; the output size is explicit so
/// that asymmetric (causal) padding needs no second padding field.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConvGeometry {
    pub batch: usize,
    pub cin: usize,
    pub h: usize,
    pub w: usize,
    pub cout: usize,
    pub kh: usize,
    pub kw: usize,
    pub stride: [usize; 2],
    pub pad: [usize; 2],
    pub dilation: [usize; 2],
    pub out: [usize; 2],
}

/// Padding of a temporal convolution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TemporalPadding {
    /// Centred: `(k - 1) / 2` on the left, the rest on the right (PyTorch's `padding='same'`).
    Same,
    /// Left only (`k - 1`): this convolution's output at t sees inputs up to t (the whole
    /// model still sees up to 8 samples ahead through pooling, see docs/model.md).
    Causal,
}

impl ConvGeometry {
    /// A PyTorch `Conv2d` with symmetric padding and no dilation on input `[B, Cin, H, W]`.
    pub fn conv2d(
        input: [usize; 4],
        cout: usize,
        kernel: [usize; 2],
        stride: usize,
        pad: usize,
    ) -> Result<Self> {
        if stride == 0 {
            return Err(Error::shape("conv2d", "stride must be at least 1"));
        }
        let [batch, cin, h, w] = input;
        let out_size = |n: usize, k: usize| (n + 2 * pad).checked_sub(k).map(|v| v / stride + 1);
        let (Some(oh), Some(ow)) = (out_size(h, kernel[0]), out_size(w, kernel[1])) else {
            return Err(Error::shape(
                "conv2d",
                format!("kernel {kernel:?} larger than padded input {h}x{w} (padding {pad})"),
            ));
        };
        let g = ConvGeometry {
            batch,
            cin,
            h,
            w,
            cout,
            kh: kernel[0],
            kw: kernel[1],
            stride: [stride; 2],
            pad: [pad; 2],
            dilation: [1, 1],
            out: [oh, ow],
        };
        g.validate("conv2d")?;
        Ok(g)
    }

    /// A PyTorch `Conv1d` (stride 1) on `[B, Cin, T]` whose output keeps length T.
    pub fn temporal(
        batch: usize,
        cin: usize,
        t: usize,
        cout: usize,
        k: usize,
        padding: TemporalPadding,
    ) -> Result<Self> {
        if k == 0 {
            return Err(Error::shape("conv1d", "kernel size must be at least 1"));
        }
        let left = match padding {
            TemporalPadding::Same => (k - 1) / 2,
            TemporalPadding::Causal => k - 1,
        };
        let g = ConvGeometry {
            batch,
            cin,
            h: 1,
            w: t,
            cout,
            kh: 1,
            kw: k,
            stride: [1, 1],
            pad: [0, left],
            dilation: [1, 1],
            out: [1, t],
        };
        g.validate("conv1d")?;
        Ok(g)
    }

    fn validate(&self, op: &'static str) -> Result<()> {
        let sizes = [
            self.batch,
            self.cin,
            self.h,
            self.w,
            self.cout,
            self.kh,
            self.kw,
            self.out[0],
            self.out[1],
        ];
        if sizes.contains(&0) {
            return Err(Error::shape(op, format!("empty dimension in {self:?}")));
        }
        Ok(())
    }

    pub fn input_shape(&self) -> [usize; 4] {
        [self.batch, self.cin, self.h, self.w]
    }
    pub fn weight_shape(&self) -> [usize; 4] {
        [self.cout, self.cin, self.kh, self.kw]
    }
    pub fn output_shape(&self) -> [usize; 4] {
        [self.batch, self.cout, self.out[0], self.out[1]]
    }
    /// Multiply-adds times two, counting padded taps as the model's necessary work.
    pub fn flops(&self) -> u64 {
        2 * (self.batch * self.cout * self.out[0] * self.out[1] * self.cin * self.kh * self.kw)
            as u64
    }

    /// The parameters of the whole K; a dispatch sets its part (`k_begin..k_end`).
    fn params(&self, op: &'static str) -> Result<ConvParams> {
        let d = |v| dim(op, v);
        Ok(ConvParams {
            batch: d(self.batch)?,
            cin: d(self.cin)?,
            h: d(self.h)?,
            w: d(self.w)?,
            cout: d(self.cout)?,
            oh: d(self.out[0])?,
            ow: d(self.out[1])?,
            kh: d(self.kh)?,
            kw: d(self.kw)?,
            sh: d(self.stride[0])?,
            sw: d(self.stride[1])?,
            ph: d(self.pad[0])?,
            pw: d(self.pad[1])?,
            dh: d(self.dilation[0])?,
            dw: d(self.dilation[1])?,
            k_begin: 0,
            k_end: d(self.cin * self.kh * self.kw)?,
        })
    }
}

fn run(
    rec: &mut Recorder,
    op: &'static str,
    g: &ConvGeometry,
    input: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
    relu: bool,
    out: &Tensor,
) -> Result<()> {
    if let Some(b) = bias {
        expect(op, b, &[g.cout])?;
    }
    if let Some(r) = residual {
        if r.len() != out.len() {
            return Err(Error::shape(
                op,
                format!(
                    "residual '{}' {:?} does not match output {:?}",
                    r.name(),
                    r.shape(),
                    out.shape()
                ),
            ));
        }
    }
    // The software adapters' family takes every convolution.
    let cpu = rec.ctx().kernels == KernelFamily::Cpu;
    let entry = if cpu { "conv_cpu" } else { "main" };
    let spec = gemm_tile::apply(KernelSpec::<ConvParams>::new(&CONV, entry, BINDINGS))
        .with_bool("HAS_BIAS", bias.is_some())
        .with_bool("HAS_RESIDUAL", residual.is_some())
        .with_bool("RELU", relu);
    let columns = g.batch * g.out[0] * g.out[1];
    let grid = if cpu {
        // Blocks of positions within each output row, so that a block never spans two.
        [
            dim(op, g.batch * g.out[0] * g.out[1].div_ceil(CPU_POSITIONS))?,
            dim(op, g.cout.div_ceil(CPU_CHANNELS))?,
            1,
        ]
    } else {
        [
            dim(op, (columns as u64).div_ceil(gemm_tile::TN as u64) as usize)?,
            dim(op, (g.cout as u64).div_ceil(gemm_tile::TM as u64) as usize)?,
            1,
        ]
    };
    let per = if cpu {
        cpu_block::K_PER_DISPATCH
    } else {
        gemm_tile::K_PER_DISPATCH
    };
    let unused = rec.ctx().unused().clone();
    let buffers = [
        input,
        weight,
        bias.unwrap_or(&unused),
        residual.unwrap_or(&unused),
        out,
    ];
    let mut params = g.params(op)?;
    for (begin, end) in k_ranges(g.cin * g.kh * g.kw, per) {
        params.k_begin = dim(op, begin)?;
        params.k_end = dim(op, end)?;
        let work = if cpu {
            // Whole 16 x 16 blocks within each output row.
            cpu_block::work(g.batch * g.out[0], g.cout, g.out[1], end - begin)
        } else {
            gemm_tile::work(g.cout, columns, end - begin)
        };
        rec.dispatch(&spec, &params, &buffers, grid, work)?;
    }
    Ok(())
}

/// `out = relu?(conv2d(input, weight) + bias + residual)` with PyTorch layouts: input
/// `[B, Cin, H, W]`, weight `[Cout, Cin, KH, KW]`, out `[B, Cout, OH, OW]`.
pub fn conv2d(
    rec: &mut Recorder,
    g: &ConvGeometry,
    input: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    residual: Option<&Tensor>,
    relu: bool,
    out: &Tensor,
) -> Result<()> {
    expect("conv2d", input, &g.input_shape())?;
    expect("conv2d", weight, &g.weight_shape())?;
    expect("conv2d", out, &g.output_shape())?;
    run(rec, "conv2d", g, input, weight, bias, residual, relu, out)
}

/// Temporal convolution on `[B, Cin, T]` with weight `[Cout, Cin, K]` into `[B, Cout, T]`.
pub fn conv1d(
    rec: &mut Recorder,
    padding: TemporalPadding,
    input: &Tensor,
    weight: &Tensor,
    bias: Option<&Tensor>,
    relu: bool,
    out: &Tensor,
) -> Result<()> {
    let [b, cin, t] = f32_dims::<3>("conv1d", input)?;
    let [cout, wcin, k] = f32_dims::<3>("conv1d", weight)?;
    if wcin != cin {
        return Err(Error::shape(
            "conv1d",
            format!(
                "weight '{}' {:?} expects {wcin} input channels, input '{}' has {cin}",
                weight.name(),
                weight.shape(),
                input.name()
            ),
        ));
    }
    let g = ConvGeometry::temporal(b, cin, t, cout, k, padding)?;
    expect("conv1d", out, &[b, cout, t])?;
    run(rec, "conv1d", &g, input, weight, bias, None, relu, out)
}
