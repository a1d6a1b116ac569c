//! MRG-Net on the GPU: the weights uploaded once (batch norm folded into the convolutions), and
//! a [`Session`] that records a whole inference into one command encoder and reads the outputs
//! back once. Every variant of the training tool, causal or not, features or frames mode.

pub mod config;
pub mod weights;

use std::collections::HashMap;
use std::sync::Mutex;

use crate::error::{Error, Result};
use crate::gpu::tensor::DType;
use crate::gpu::{Context, Recorder, Tensor};
use crate::kernels::conv::{self, ConvGeometry, TemporalPadding};
use crate::kernels::lstm::{self, LstmWeights};
use crate::kernels::rgcn::{self, Edge, GraphBuffers, RelGraph};
use crate::kernels::{elementwise, head, layout, matmul, pool, tcn};
pub use config::{InputMode, ModelConfig, Variant, WeightsMeta};
pub use weights::Weights;

/// The video input of one trial.
#[derive(Debug, Clone)]
pub enum Video {
    /// `[T, feature_dim]` precomputed per-sample features.
    Features(Vec<f32>),
    /// `[T, 3, S, S]` frames, resized and normalised (see `io::frames`).
    Frames(Vec<f32>),
}

/// One trial's inputs at the model's sample rate, already aligned: `t` samples of each.
#[derive(Debug, Clone)]
pub struct Inputs {
    pub t: usize,
    pub video: Option<Video>,
    /// `[T, 13]` z-scored arm inputs (see `io::kinematics`).
    pub left: Option<Vec<f32>>,
    pub right: Option<Vec<f32>>,
}

/// What one inference returns.
#[derive(Debug, Clone)]
pub struct Outputs {
    pub t: usize,
    pub classes: usize,
    /// `[T, classes]`
    pub logits: Vec<f32>,
    /// `[T, classes]`, softmax of the logits.
    pub probs: Vec<f32>,
    pub labels: Vec<usize>,
    /// Filled by [`Session::run_with_intermediates`]: `u`, `s`, `k_left`, `k_right` or `k`,
    /// `gcn<i>`, named as in the training tool's golden vectors.
    pub intermediates: HashMap<String, Vec<f32>>,
}

struct ConvW {
    weight: Tensor,
    bias: Tensor,
}

struct Tcn {
    enc: Vec<ConvW>,
    dec: Vec<ConvW>,
}

struct Arm {
    tcn: Tcn,
    lstm: LstmWeights,
}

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

struct ResNet {
    stem: FoldedConv,
    blocks: Vec<Block>,
    fc_w: Tensor,
    fc_b: Tensor,
}

struct GcnLayer {
    w_all: Tensor,
    bias: Tensor,
}

const BN_EPS: f32 = 1e-5;

fn upload(ctx: &Context, w: &Weights, name: &str) -> Result<Tensor> {
    let t = w.tensor(name)?;
    ctx.upload(name, &t.shape, &t.data)
}

fn load_tcn(ctx: &Context, w: &Weights, prefix: &str, cfg: &ModelConfig) -> Result<Tcn> {
    let convs = |part: &str, n: usize| -> Result<Vec<ConvW>> {
        (0..n)
            .map(|i| {
                Ok(ConvW {
                    weight: upload(ctx, w, &format!("{prefix}.{part}.{i}.weight"))?,
                    bias: upload(ctx, w, &format!("{prefix}.{part}.{i}.bias"))?,
                })
            })
            .collect()
    };
    Ok(Tcn {
        enc: convs("enc", cfg.encoder.len())?,
        dec: convs("dec", cfg.decoder.len())?,
    })
}

fn load_arm(
    ctx: &Context,
    w: &Weights,
    prefix: &str,
    cin: usize,
    cfg: &ModelConfig,
) -> Result<Arm> {
    let t = |n: &str| w.tensor(&format!("{prefix}.lstm.{n}")).map(|t| t.data);
    let lstm = LstmWeights::upload(
        ctx,
        &format!("{prefix}.lstm"),
        cin,
        cfg.hidden,
        &t("weight_ih_l0")?,
        &t("weight_hh_l0")?,
        &t("bias_ih_l0")?,
        &t("bias_hh_l0")?,
    )?;
    Ok(Arm {
        tcn: load_tcn(ctx, w, &format!("{prefix}.tcn"), cfg)?,
        lstm,
    })
}

fn fold(
    ctx: &Context,
    w: &Weights,
    conv: &str,
    bn: &str,
    stride: usize,
    pad: usize,
) -> Result<FoldedConv> {
    let cw = w.tensor(&format!("{conv}.weight"))?;
    let g = |p: &str| w.tensor(&format!("{bn}.{p}")).map(|t| t.data);
    let (gamma, beta, mean, var) = (
        g("weight")?,
        g("bias")?,
        g("running_mean")?,
        g("running_var")?,
    );
    let cout = cw.shape[0];
    let per = cw.data.len() / cout;
    let mut weight = cw.data.clone();
    let mut bias = vec![0.0; cout];
    for c in 0..cout {
        let scale = gamma[c] / (var[c] + BN_EPS).sqrt();
        weight[c * per..(c + 1) * per]
            .iter_mut()
            .for_each(|v| *v *= scale);
        bias[c] = beta[c] - mean[c] * scale;
    }
    Ok(FoldedConv {
        conv: ConvW {
            weight: ctx.upload(&format!("{conv}.folded"), &cw.shape, &weight)?,
            bias: ctx.upload(&format!("{bn}.folded_bias"), &[cout], &bias)?,
        },
        cout,
        k: cw.shape[2],
        stride,
        pad,
    })
}

fn load_resnet(ctx: &Context, w: &Weights) -> Result<ResNet> {
    let stem = fold(ctx, w, "resnet.conv1", "resnet.bn1", 2, 3)?;
    let mut blocks = Vec::new();
    for layer in 1..=4 {
        for b in 0..2 {
            let p = format!("resnet.layer{layer}.{b}");
            let stride = if b == 0 && layer > 1 { 2 } else { 1 };
            blocks.push(Block {
                conv1: fold(
                    ctx,
                    w,
                    &format!("{p}.conv1"),
                    &format!("{p}.bn1"),
                    stride,
                    1,
                )?,
                conv2: fold(ctx, w, &format!("{p}.conv2"), &format!("{p}.bn2"), 1, 1)?,
                downsample: if stride == 2 {
                    Some(fold(
                        ctx,
                        w,
                        &format!("{p}.downsample.0"),
                        &format!("{p}.downsample.1"),
                        2,
                        0,
                    )?)
                } else {
                    None
                },
            });
        }
    }
    Ok(ResNet {
        stem,
        blocks,
        fc_w: upload(ctx, w, "resnet.fc.weight")?,
        fc_b: upload(ctx, w, "resnet.fc.bias")?,
    })
}

/// The graph of a variant (docs/model.md): video 0, left 1, right 2.
pub fn variant_graph(v: Variant) -> Option<RelGraph> {
    let mrg = RelGraph::mrg_net();
    match v {
        Variant::MrgNet => Some(mrg),
        // GCN-KV: the same six edges, all in one relation (a plain GCN).
        Variant::GcnKv => {
            let edges = mrg.edges.iter().map(|e| Edge { rel: 0, ..*e }).collect();
            Some(RelGraph::new(mrg.nodes, 1, edges).expect("valid graph"))
        }
        _ => None,
    }
}

/// Intermediate buffers kept between runs, by name; a new shape replaces the old buffer.
#[derive(Default)]
struct BufferPool {
    buffers: HashMap<String, Tensor>,
}

impl BufferPool {
    fn get(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::F32)
    }
    fn get_u32(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::U32)
    }
    fn get_typed(
        &mut self,
        ctx: &Context,
        name: &str,
        shape: &[usize],
        dtype: DType,
    ) -> Result<Tensor> {
        if let Some(t) = self.buffers.get(name) {
            if t.shape() == shape && t.dtype() == dtype {
                return Ok(t.clone());
            }
        }
        let t = match dtype {
            DType::F32 => ctx.zeros(name, shape)?,
            DType::U32 => ctx.zeros_u32(name, shape)?,
        };
        self.buffers.insert(name.to_string(), t.clone());
        Ok(t)
    }
}

/// A loaded model on a device: holds the context, the uploaded weights and reusable buffers,
/// so many trials run without re-creating any of them.
pub struct Session {
    ctx: Context,
    pub meta: WeightsMeta,
    video_tcn: Option<Tcn>,
    resnet: Option<ResNet>,
    left: Option<Arm>,
    right: Option<Arm>,
    kin: Option<Arm>,
    gcn: Vec<GcnLayer>,
    graph: Option<GraphBuffers>,
    fc_w: Tensor,
    fc_b: Tensor,
    pool: Mutex<BufferPool>,
}

impl Session {
    /// Upload `weights` to `ctx` (once) and build the relation weights from their bases.
    pub fn new(ctx: Context, weights: &Weights) -> Result<Session> {
        let meta = weights.meta.clone();
        let cfg = &meta.model;
        let v = cfg.variant;
        let video_tcn = if v.uses_video() {
            Some(load_tcn(&ctx, weights, "video_tcn", cfg)?)
        } else {
            None
        };
        let resnet = if v.uses_video() && cfg.input_mode == InputMode::Frames {
            Some(load_resnet(&ctx, weights)?)
        } else {
            None
        };
        let (mut left, mut right, mut kin) = (None, None, None);
        if v == Variant::TcnKvNoSplit {
            kin = Some(load_arm(&ctx, weights, "kin", 2 * cfg.arm_dim, cfg)?);
        } else if v.uses_kinematics() {
            left = Some(load_arm(&ctx, weights, "left", cfg.arm_dim, cfg)?);
            right = Some(load_arm(&ctx, weights, "right", cfg.arm_dim, cfg)?);
        }
        let graph = variant_graph(v);
        let mut gcn = Vec::new();
        if let Some(g) = &graph {
            let mut rec = Recorder::new(&ctx);
            for l in 0..cfg.gcn_layers {
                let w_all = ctx.zeros(
                    &format!("gcn.{l}.w_all"),
                    &[cfg.hidden, g.relations * cfg.hidden],
                )?;
                rgcn::rgcn_basis(
                    &mut rec,
                    &upload(&ctx, weights, &format!("gcn.{l}.bases"))?,
                    &upload(&ctx, weights, &format!("gcn.{l}.coeff"))?,
                    &w_all,
                )?;
                gcn.push(GcnLayer {
                    w_all,
                    bias: upload(&ctx, weights, &format!("gcn.{l}.bias"))?,
                });
            }
            rec.submit()?;
        }
        let graph = graph.map(|g| g.upload(&ctx)).transpose()?;
        let (fc_w, fc_b) = (
            upload(&ctx, weights, "fc.weight")?,
            upload(&ctx, weights, "fc.bias")?,
        );
        Ok(Session {
            ctx,
            meta,
            video_tcn,
            resnet,
            left,
            right,
            kin,
            gcn,
            graph,
            fc_w,
            fc_b,
            pool: Mutex::new(BufferPool::default()),
        })
    }

    pub fn ctx(&self) -> &Context {
        &self.ctx
    }

    /// Run one trial (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn run(&self, inputs: &Inputs) -> Result<Outputs> {
        pollster::block_on(self.run_inner(inputs, false))
    }

    /// As [`Session::run`], also reading back every intermediate (for parity tests); still one
    /// read-back.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn run_with_intermediates(&self, inputs: &Inputs) -> Result<Outputs> {
        pollster::block_on(self.run_inner(inputs, true))
    }

    /// [`Session::run`] as a future: the way to run in a browser. Runs of one session must not
    /// overlap (the page waits for one before starting the next).
    pub async fn run_async(&self, inputs: &Inputs) -> Result<Outputs> {
        self.run_inner(inputs, false).await
    }

    fn check_inputs(&self, x: &Inputs) -> Result<()> {
        let cfg = &self.meta.model;
        if x.t == 0 {
            return Err(Error::shape("inputs", "the trial has no samples"));
        }
        let check = |what: &str, data: Option<&Vec<f32>>, per: usize| -> Result<()> {
            match data {
                None => Err(Error::shape(
                    "inputs",
                    format!("variant {} needs {what}", cfg.variant.name()),
                )),
                Some(d) if d.len() != x.t * per => Err(Error::shape(
                    "inputs",
                    format!(
                        "{what} has {} values, expected {} samples x {per}",
                        d.len(),
                        x.t
                    ),
                )),
                Some(d) if d.iter().any(|v| !v.is_finite()) => Err(Error::shape(
                    "inputs",
                    format!("{what} contains NaN or infinity"),
                )),
                Some(_) => Ok(()),
            }
        };
        if cfg.variant.uses_video() {
            match (&x.video, cfg.input_mode) {
                (Some(Video::Features(f)), InputMode::Features) => {
                    check("video features", Some(f), cfg.feature_dim)?
                }
                (Some(Video::Frames(f)), InputMode::Frames) => {
                    check("video frames", Some(f), 3 * cfg.image_size * cfg.image_size)?
                }
                (None, _) => {
                    return Err(Error::shape(
                        "inputs",
                        format!("variant {} needs video", cfg.variant.name()),
                    ))
                }
                (Some(_), mode) => {
                    return Err(Error::shape(
                        "inputs",
                        format!("this model takes video as {mode:?}"),
                    ))
                }
            }
        }
        if cfg.variant.uses_kinematics() {
            check("left-arm kinematics", x.left.as_ref(), cfg.arm_dim)?;
            check("right-arm kinematics", x.right.as_ref(), cfg.arm_dim)?;
        }
        Ok(())
    }

    #[cfg(not(target_arch = "wasm32"))]
    /// ResNet-18 features u_t of `t` frames (`[t, 3, S, S]`, normalised) of a frames-mode
    /// model, read back as `[t, feature_dim]`.
    pub fn frame_features(&self, frames: &[f32], t: usize) -> Result<Vec<f32>> {
        let net = self.resnet.as_ref().ok_or_else(|| {
            Error::usage("this model has no ResNet-18 (it is not a frames-mode model)")
        })?;
        let s = self.meta.model.image_size;
        if t == 0 || frames.len() != t * 3 * s * s {
            return Err(Error::usage(format!(
                "{} frame values for {t} frames of 3x{s}x{s}",
                frames.len()
            )));
        }
        let mut pool = self.pool.lock().unwrap();
        let u = self.resnet_features(&mut pool, net, frames, t)?;
        self.ctx.read(&u)
    }

    fn write(&self, t: &Tensor, data: &[f32]) {
        self.ctx
            .queue
            .write_buffer(&t.buffer, 0, bytemuck::cast_slice(data));
        crate::gpu::context::Counters::add(&self.ctx.counters.bytes_uploaded, t.bytes());
    }

    // The pool's guard is held across the read-back so that two runs never share buffers.
    #[allow(clippy::await_holding_lock)]
    async fn run_inner(&self, x: &Inputs, keep: bool) -> Result<Outputs> {
        self.check_inputs(x)?;
        let ctx = &self.ctx;
        let cfg = &self.meta.model;
        let (t, h) = (x.t, cfg.hidden);
        let mut pool = self.pool.lock().unwrap();
        let mut kept: Vec<(String, Tensor)> = Vec::new();
        let mut nodes: Vec<Tensor> = Vec::new();

        // Frames mode runs ResNet-18 chunk by chunk, each in its own submit: the frames of a
        // trial rarely fit one storage binding. The rest is one encoder.
        let u = match (&x.video, &self.resnet) {
            (Some(Video::Frames(frames)), Some(net)) => {
                Some(self.resnet_features(&mut pool, net, frames, t)?)
            }
            (Some(Video::Features(f)), None) if self.video_tcn.is_some() => {
                let u = pool.get(ctx, "input.video", &[t, cfg.feature_dim])?;
                self.write(&u, f);
                Some(u)
            }
            _ => None,
        };
        let mut rec = Recorder::new(ctx);
        if let (Some(u), Some(vt)) = (&u, &self.video_tcn) {
            let s = self.tcn_branch(&mut rec, &mut pool, "video", vt, u, t, cfg.feature_dim)?;
            kept.push(("u".into(), u.clone()));
            kept.push(("s".into(), s.clone()));
            nodes.push(s);
        }
        if let Some(arm) = &self.kin {
            let (l, r) = (x.left.as_ref().unwrap(), x.right.as_ref().unwrap());
            let both: Vec<f32> = (0..t)
                .flat_map(|i| {
                    let a = cfg.arm_dim;
                    l[i * a..(i + 1) * a]
                        .iter()
                        .chain(&r[i * a..(i + 1) * a])
                        .copied()
                })
                .collect();
            let input = pool.get(ctx, "input.kin", &[t, 2 * cfg.arm_dim])?;
            self.write(&input, &both);
            let k = self.arm_branch(&mut rec, &mut pool, "kin", arm, &input, t)?;
            kept.push(("k".into(), k.clone()));
            nodes.push(k);
        }
        for (name, arm, data) in [
            ("k_left", &self.left, &x.left),
            ("k_right", &self.right, &x.right),
        ] {
            if let (Some(arm), Some(data)) = (arm, data) {
                let input = pool.get(ctx, &format!("input.{name}"), &[t, cfg.arm_dim])?;
                self.write(&input, data);
                let k = self.arm_branch(&mut rec, &mut pool, name, arm, &input, t)?;
                kept.push((name.into(), k.clone()));
                nodes.push(k);
            }
        }
        let n = nodes.len();
        let mut feat = if n == 1 {
            nodes[0].clone()
        } else {
            let cat = pool.get(ctx, "nodes", &[t, n * h])?;
            layout::concat_cols(&mut rec, &nodes.iter().collect::<Vec<_>>(), &cat)?;
            cat
        };
        if let Some(graph) = &self.graph {
            let mut hcur = feat.reshaped(&[t, 3, h])?;
            for (i, layer) in self.gcn.iter().enumerate() {
                let msgs = pool.get(ctx, "gcn.messages", &[3 * t, graph.relations * h])?;
                let name = format!("gcn{i}");
                let out = pool.get(ctx, &name, &[t, 3, h])?;
                rgcn::rgcn_layer(
                    &mut rec,
                    graph,
                    &hcur,
                    &layer.w_all,
                    Some(&layer.bias),
                    true,
                    &msgs,
                    &out,
                )?;
                kept.push((name, out.clone()));
                hcur = out;
            }
            feat = hcur.reshaped(&[t, 3 * h])?;
        }
        let c = cfg.num_classes;
        let logits = pool.get(ctx, "logits", &[t, c])?;
        matmul::linear(
            &mut rec,
            &feat,
            &self.fc_w,
            Some(&self.fc_b),
            false,
            &logits,
        )?;
        let probs = pool.get(ctx, "probs", &[t, c])?;
        let labels = pool.get_u32(ctx, "labels", &[t])?;
        head::softmax_argmax(&mut rec, &logits, &probs, &labels)?;

        let mut read: Vec<&Tensor> = vec![&logits, &probs, &labels];
        if keep {
            read.extend(kept.iter().map(|(_, t)| t));
        }
        let mut back = rec.finish_read_async(&read).await?;
        let labels = back[2].iter().map(|v| v.to_bits() as usize).collect();
        let mut intermediates = HashMap::new();
        if keep {
            for ((name, _), data) in kept.iter().zip(back.drain(3..)) {
                intermediates.insert(name.clone(), data);
            }
        }
        let probs = back.remove(1);
        let logits = back.remove(0);
        Ok(Outputs {
            t,
            classes: c,
            logits,
            probs,
            labels,
            intermediates,
        })
    }

    /// ED-TCN on a time-major `[T, C]` input; returns time-major `[T, hidden]`.
    fn tcn_branch(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        net: &Tcn,
        x_tc: &Tensor,
        t: usize,
        c: usize,
    ) -> Result<Tensor> {
        let ctx = &self.ctx;
        let x_ct = pool.get(ctx, &format!("{name}.in_ct"), &[1, c, t])?;
        layout::transpose(rec, &x_tc.reshaped(&[1, t, c])?, &x_ct)?;
        let y = self.tcn(rec, pool, name, net, &x_ct, t)?;
        let h = self.meta.model.hidden;
        let out = pool.get(ctx, &format!("{name}.out_tc"), &[1, t, h])?;
        layout::transpose(rec, &y, &out)?;
        out.reshaped(&[t, h])
    }

    /// Lea's ED-TCN on `[1, C, T]`. Each level runs at its real length (T, ceil(T/2), ...),
    /// which equals the training tool's pad-to-a-multiple-of-8 with masking (docs/model.md).
    fn tcn(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        net: &Tcn,
        x: &Tensor,
        t: usize,
    ) -> Result<Tensor> {
        let ctx = &self.ctx;
        let cfg = &self.meta.model;
        let padding = if cfg.causal {
            TemporalPadding::Causal
        } else {
            TemporalPadding::Same
        };
        let mut lens = vec![t];
        for _ in &net.enc {
            lens.push(lens.last().unwrap().div_ceil(2));
        }
        let mut h = x.clone();
        for (i, c) in net.enc.iter().enumerate() {
            let w = c.bias.len();
            let y = pool.get(ctx, &format!("{name}.enc{i}.conv"), &[1, w, lens[i]])?;
            conv::conv1d(rec, padding, &h, &c.weight, Some(&c.bias), false, &y)?;
            let n = pool.get(ctx, &format!("{name}.enc{i}.norm"), &[1, w, lens[i]])?;
            tcn::channel_norm(rec, &y, &n)?;
            let p = pool.get(ctx, &format!("{name}.enc{i}.pool"), &[1, w, lens[i + 1]])?;
            tcn::max_pool_time(rec, &n, 2, &p)?;
            h = p;
        }
        let levels = net.enc.len();
        for (i, c) in net.dec.iter().enumerate() {
            let len = lens[levels - 1 - i];
            let cin = h.shape()[1];
            let up = pool.get(ctx, &format!("{name}.dec{i}.up"), &[1, cin, len])?;
            tcn::upsample_time(rec, &h, 2, &up)?;
            let w = c.bias.len();
            let y = pool.get(ctx, &format!("{name}.dec{i}.conv"), &[1, w, len])?;
            conv::conv1d(rec, padding, &up, &c.weight, Some(&c.bias), false, &y)?;
            let n = pool.get(ctx, &format!("{name}.dec{i}.norm"), &[1, w, len])?;
            tcn::channel_norm(rec, &y, &n)?;
            h = n;
        }
        Ok(h)
    }

    /// One arm: ED-TCN and LSTM on `[T, C]`, averaged -> `[T, hidden]`.
    fn arm_branch(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        arm: &Arm,
        x_tc: &Tensor,
        t: usize,
    ) -> Result<Tensor> {
        let ctx = &self.ctx;
        let c = x_tc.shape()[1];
        let h = self.meta.model.hidden;
        let tcn_out = self.tcn_branch(rec, pool, name, &arm.tcn, x_tc, t, c)?;
        let gates = pool.get(ctx, &format!("{name}.lstm.gates"), &[t, 1, 4 * h])?;
        let y = pool.get(ctx, &format!("{name}.lstm.y"), &[t, 1, h])?;
        let hn = pool.get(ctx, &format!("{name}.lstm.h_n"), &[1, h])?;
        let cn = pool.get(ctx, &format!("{name}.lstm.c_n"), &[1, h])?;
        lstm::lstm(
            rec,
            &arm.lstm,
            &x_tc.reshaped(&[t, 1, c])?,
            None,
            &gates,
            &y,
            &hn,
            &cn,
        )?;
        let k = pool.get(ctx, &format!("{name}.k"), &[t, h])?;
        elementwise::average(rec, &tcn_out, &y, &k)?;
        Ok(k)
    }

    /// ResNet-18 on `[T, 3, S, S]` frames in chunks that fit the adapter -> `[T, feature_dim]`.
    fn resnet_features(
        &self,
        pool: &mut BufferPool,
        net: &ResNet,
        frames: &[f32],
        t: usize,
    ) -> Result<Tensor> {
        let ctx = &self.ctx;
        let cfg = &self.meta.model;
        let s = cfg.image_size;
        let frame_len = 3 * s * s;
        // The largest tensor per frame: the input (3 x S^2) or the stem's output (width x (S/2)^2).
        let per_frame =
            ((3 * s * s).max(cfg.resnet_width * s.div_ceil(2) * s.div_ceil(2)) * 4) as u64;
        let chunk =
            (ctx.limits.max_storage_buffer_binding_size / per_frame.max(1)).clamp(1, 32) as usize;
        let u = pool.get(ctx, "resnet.u", &[t, cfg.feature_dim])?;
        for start in (0..t).step_by(chunk) {
            let n = chunk.min(t - start);
            let input = pool.get(ctx, "resnet.input", &[n, 3, s, s])?;
            self.write(&input, &frames[start * frame_len..(start + n) * frame_len]);
            let mut rec = Recorder::new(ctx);
            let mut h =
                self.folded(&mut rec, pool, "resnet.stem", &net.stem, &input, None, true)?;
            let [b, c, hh, ww] = h.dims::<4>("resnet")?;
            let (ph, pw) = (
                pool::max_pool_out(hh, 3, 2, 1).unwrap_or(1),
                pool::max_pool_out(ww, 3, 2, 1).unwrap_or(1),
            );
            let pooled = pool.get(ctx, "resnet.maxpool", &[b, c, ph, pw])?;
            pool::max_pool2d(&mut rec, &h, 3, 2, 1, &pooled)?;
            h = pooled;
            for (i, blk) in net.blocks.iter().enumerate() {
                let mid = self.folded(
                    &mut rec,
                    pool,
                    &format!("resnet.block{i}.a"),
                    &blk.conv1,
                    &h,
                    None,
                    true,
                )?;
                let idt = match &blk.downsample {
                    Some(ds) => {
                        let name = format!("resnet.block{i}.ds");
                        self.folded(&mut rec, pool, &name, ds, &h, None, false)?
                    }
                    None => h.clone(),
                };
                h = self.folded(
                    &mut rec,
                    pool,
                    &format!("resnet.block{i}.b"),
                    &blk.conv2,
                    &mid,
                    Some(&idt),
                    true,
                )?;
            }
            let [b, c, _, _] = h.dims::<4>("resnet")?;
            let gap = pool.get(ctx, "resnet.gap", &[b, c])?;
            pool::global_avg_pool(&mut rec, &h, &gap)?;
            let fc = pool.get(ctx, "resnet.fc", &[n, cfg.feature_dim])?;
            matmul::linear(&mut rec, &gap, &net.fc_w, Some(&net.fc_b), false, &fc)?;
            rec.copy_into(&fc, &u, start * cfg.feature_dim)?;
            rec.submit()?;
        }
        Ok(u)
    }

    /// conv + folded BN, then the residual (if any) and ReLU (if `relu`), as the block wants.
    fn folded(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        f: &FoldedConv,
        x: &Tensor,
        residual: Option<&Tensor>,
        relu: bool,
    ) -> Result<Tensor> {
        let g = ConvGeometry::conv2d(x.dims::<4>("resnet")?, f.cout, [f.k, f.k], f.stride, f.pad)?;
        let out = pool.get(&self.ctx, name, &g.output_shape())?;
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
}
