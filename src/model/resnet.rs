//! ResNet-18 (frames mode): torchvision's architecture and names, batch norm folded into each
//! convolution at load, run over a trial's frames in chunks that fit the adapter.

use crate::config::ModelConfig;
use crate::error::Result;
use crate::gpu::{BufferPool, Context, Recorder, Tensor};
use crate::kernels::conv::{self, ConvGeometry};
use crate::kernels::{matmul, pool};
use crate::model::load::TensorLoader;
use crate::model::temporal::ConvW;

const BN_EPS: f32 = 1e-5;

/// A convolution with its batch norm folded in: `w' = w * g / sqrt(v + eps)`,
/// `b' = beta - mean * g / sqrt(v + eps)`.
struct FoldedConv {
    conv: ConvW,
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
}

struct Block {
    conv1: FoldedConv,
    conv2: FoldedConv,
    downsample: Option<FoldedConv>,
}

pub(crate) struct ResNet {
    stem: FoldedConv,
    blocks: Vec<Block>,
    fc_w: Tensor,
    fc_b: Tensor,
}

/// Convolution `{conv}.weight [cout, cin, k, k]` (no bias) and batch norm `{bn}.*`, folded.
fn fold(
    l: &TensorLoader,
    conv: &str,
    bn: &str,
    [cout, cin, k]: [usize; 3],
    stride: usize,
    pad: usize,
) -> Result<FoldedConv> {
    let cw = l.take(&format!("{conv}.weight"), &[cout, cin, k, k])?;
    let g = |p: &str| l.take(&format!("{bn}.{p}"), &[cout]).map(|t| t.data);
    let (gamma, beta, mean, var) = (
        g("weight")?,
        g("bias")?,
        g("running_mean")?,
        g("running_var")?,
    );
    // A negative variance folds to NaN, which would surface only as non-finite outputs (the
    // loader has refused non-finite values already).
    if let Some(c) = var.iter().position(|v| *v < 0.0) {
        return Err(l.err(format!(
            "tensor '{bn}.running_var' holds {} at channel {c}: a variance must be 0 or more",
            var[c]
        )));
    }
    let per = cin * k * k;
    let mut weight = cw.data;
    let mut bias = vec![0.0; cout];
    for c in 0..cout {
        let scale = gamma[c] / (var[c] + BN_EPS).sqrt();
        weight[c * per..(c + 1) * per]
            .iter_mut()
            .for_each(|v| *v *= scale);
        bias[c] = beta[c] - mean[c] * scale;
    }
    if !weight.iter().chain(&bias).all(|v| v.is_finite()) {
        return Err(l.err(format!(
            "'{conv}.weight' folded with batch norm '{bn}' overflows float32"
        )));
    }
    Ok(FoldedConv {
        conv: ConvW {
            weight: l
                .ctx
                .upload(&format!("{conv}.folded"), &cw.shape, &weight)?,
            bias: l.ctx.upload(&format!("{bn}.folded_bias"), &[cout], &bias)?,
        },
        cout,
        k,
        stride,
        pad,
    })
}

impl ResNet {
    /// `resnet.*`: stem, four stages of two basic blocks (the first block of stages 2-4 halves
    /// the resolution and has a 1x1 downsample), and `fc` to `feature_dim`.
    pub fn load(l: &TensorLoader, cfg: &ModelConfig) -> Result<ResNet> {
        let w = cfg.resnet_width;
        let stem = fold(l, "resnet.conv1", "resnet.bn1", [w, 3, 7], 2, 3)?;
        let mut blocks = Vec::new();
        let mut c = w;
        for (stage, width) in [(1, w), (2, 2 * w), (3, 4 * w), (4, 8 * w)] {
            for b in 0..2 {
                let p = format!("resnet.layer{stage}.{b}");
                let (cin, stride) = if b == 0 {
                    (c, if stage > 1 { 2 } else { 1 })
                } else {
                    (width, 1)
                };
                let conv = |i: usize, cin: usize, stride: usize| {
                    let names = (format!("{p}.conv{i}"), format!("{p}.bn{i}"));
                    fold(l, &names.0, &names.1, [width, cin, 3], stride, 1)
                };
                let downsample = if stride == 2 {
                    let (cv, bn) = (format!("{p}.downsample.0"), format!("{p}.downsample.1"));
                    Some(fold(l, &cv, &bn, [width, cin, 1], 2, 0)?)
                } else {
                    None
                };
                blocks.push(Block {
                    conv1: conv(1, cin, stride)?,
                    conv2: conv(2, width, 1)?,
                    downsample,
                });
            }
            c = width;
        }
        Ok(ResNet {
            stem,
            blocks,
            fc_w: l.upload("resnet.fc.weight", &[cfg.feature_dim, 8 * w])?,
            fc_b: l.upload("resnet.fc.bias", &[cfg.feature_dim])?,
        })
    }

    /// Frames that fit one chunk: the largest tensor per frame is the input (3 x S^2) or the
    /// stem's output (width x (S/2)^2), and every tensor must fit one storage binding.
    fn chunk(ctx: &Context, cfg: &ModelConfig) -> usize {
        let s = cfg.image_size;
        let per_frame =
            ((3 * s * s).max(cfg.resnet_width * s.div_ceil(2) * s.div_ceil(2)) * 4) as u64;
        (ctx.limits.max_storage_buffer_binding_size / per_frame.max(1)).clamp(1, 32) as usize
    }

    /// ResNet-18 on `[T, 3, S, S]` frames, one submit per chunk -> `[T, feature_dim]`.
    pub fn features(
        &self,
        ctx: &Context,
        pool: &mut BufferPool,
        frames: &[f32],
        t: usize,
        cfg: &ModelConfig,
    ) -> Result<Tensor> {
        let s = cfg.image_size;
        let frame_len = 3 * s * s;
        let chunk = Self::chunk(ctx, cfg);
        let u = pool.lease(ctx, "resnet.u", &[t, cfg.feature_dim])?;
        for start in (0..t).step_by(chunk) {
            let n = chunk.min(t - start);
            let input = pool.get(ctx, "resnet.input", &[n, 3, s, s])?;
            ctx.write(&input, &frames[start * frame_len..(start + n) * frame_len])?;
            let mut rec = Recorder::new(ctx);
            let mut h = folded(
                &mut rec,
                pool,
                "resnet.stem",
                &self.stem,
                &input,
                None,
                true,
            )?;
            let [b, c, hh, ww] = h.dims::<4>("resnet")?;
            let (ph, pw) = (
                pool::max_pool_out(hh, 3, 2, 1).unwrap_or(1),
                pool::max_pool_out(ww, 3, 2, 1).unwrap_or(1),
            );
            let pooled = pool.lease(ctx, "resnet.maxpool", &[b, c, ph, pw])?;
            pool::max_pool2d(&mut rec, &h, 3, 2, 1, &pooled)?;
            h = pooled;
            for (i, blk) in self.blocks.iter().enumerate() {
                let name = |part: &str| format!("resnet.block{i}.{part}");
                let mid = folded(&mut rec, pool, &name("a"), &blk.conv1, &h, None, true)?;
                let idt = match &blk.downsample {
                    Some(ds) => folded(&mut rec, pool, &name("ds"), ds, &h, None, false)?,
                    None => h.clone(),
                };
                h = folded(
                    &mut rec,
                    pool,
                    &name("b"),
                    &blk.conv2,
                    &mid,
                    Some(&idt),
                    true,
                )?;
            }
            let [b, c, _, _] = h.dims::<4>("resnet")?;
            let gap = pool.lease(ctx, "resnet.gap", &[b, c])?;
            pool::global_avg_pool(&mut rec, &h, &gap)?;
            let fc = pool.lease(ctx, "resnet.fc", &[n, cfg.feature_dim])?;
            matmul::linear(&mut rec, &gap, &self.fc_w, Some(&self.fc_b), false, &fc)?;
            rec.copy_into(&fc, &u, start * cfg.feature_dim)?;
            rec.submit()?;
        }
        Ok(u)
    }
}

/// conv + folded BN, then the residual (if any) and ReLU (if `relu`), as the block wants.
fn folded(
    rec: &mut Recorder,
    pool: &mut BufferPool,
    name: &str,
    f: &FoldedConv,
    x: &Tensor,
    residual: Option<&Tensor>,
    relu: bool,
) -> Result<Tensor> {
    let g = ConvGeometry::conv2d(x.dims::<4>("resnet")?, f.cout, [f.k, f.k], f.stride, f.pad)?;
    let out = pool.lease(rec.ctx(), name, &g.output_shape())?;
    conv::conv2d(
        rec,
        &g,
        x,
        &f.conv.weight,
        Some(&f.conv.bias),
        residual,
        relu,
        &out,
    )?;
    Ok(out)
}
