//! MRG-Net on the GPU: the weights uploaded once (batch norm folded into the convolutions), and
//! a [`Session`] that records a whole inference into one command encoder and reads the outputs
//! back once. Every variant of the training tool, causal or not, features or frames mode.
//!
//! `load` takes the weights' tensors as the parts below need them; `temporal` holds the ED-TCNs
//! and LSTMs, `resnet` the frames-mode ResNet-18, `graph` the relational graph network.

pub mod delay;
mod graph;
mod inputs;
mod load;
mod resnet;
pub mod segments;
pub mod stream;
mod temporal;
pub mod weights;

pub use crate::config::{DelayFilter, InputMode, ModelConfig, Variant, WeightsMeta};
use crate::error::{Error, Result};
use crate::gpu::{BufferPool, Context, Recorder, Tensor};
use crate::kernels::{graph_step, head, layout, matmul};
pub use crate::trial::{Inputs, Outputs, SpeedRun, Video};
pub use graph::variant_graph;
use inputs::NodeInputs;
pub(crate) use inputs::{arm_input, input_problem};
pub use weights::Weights;

use graph::Graph;
use load::TensorLoader;
use resnet::ResNet;
use temporal::{Arm, Tcn};

/// A loaded model on a device: holds the context, the uploaded weights and reusable buffers,
/// so many trials run without re-creating any of them.
pub struct Session {
    ctx: Context,
    pub meta: WeightsMeta,
    /// The weights file, as named when loaded (for outputs and messages).
    pub weights_path: String,
    /// Tells this session's streams from another's.
    id: u64,
    /// One model, or an ensemble's members (`meta.members`), all of `meta.model`'s config.
    members: Vec<Member>,
    /// The buffers of its runs ([`Pools`]). An async lock: a run holds the pools across its
    /// read-back, and a second run started meanwhile (a browser's event loop allows it) waits
    /// for it instead of deadlocking.
    pools: async_lock::Mutex<Pools>,
    /// What every stream of this session reads, made by the first.
    step_weights: std::sync::OnceLock<stream::StepWeights>,
    /// The delay filter its runs and streams label with (`meta.delays`' first unless
    /// [`Session::set_delay`] picked another; none for a model without).
    delay: Option<DelayFilter>,
}

/// One trained model's parts on the GPU.
pub(crate) struct Member {
    pub video_tcn: Option<Tcn>,
    pub resnet: Option<ResNet>,
    /// Each arm, or (`tcn_kv_nosplit`) one branch over both arms' inputs side by side.
    pub arms: Vec<(&'static str, Arm)>,
    pub graph: Option<Graph>,
    pub fc_w: Tensor,
    pub fc_b: Tensor,
}

/// What the head reads back: logits, probabilities, labels.
struct Head {
    logits: Tensor,
    probs: Tensor,
    labels: Tensor,
}

/// A session's buffers, leased by how long they live. An intermediate lives while its member
/// runs, so every member at every speed leases the same `work` buffers (each sized for the
/// longest run, viewed at each run's length), the members one after another in the one
/// submit; only each member's logits, which the ensemble's head reads at the end, have names
/// of their own.
/// A run's inputs are written before the submit, so each speed's live in `inputs` until it. With
/// intermediates read back (`Session::run_with_intermediates`) every one lives to the end, so
/// each member at each speed then has its own pool in `kept`.
struct Pools {
    inputs: Vec<BufferPool>,
    work: BufferPool,
    kept: Vec<BufferPool>,
}

impl Member {
    fn load(l: &TensorLoader, cfg: &ModelConfig) -> Result<Member> {
        let v = cfg.variant;
        let video_tcn = if v.uses_video() {
            Some(Tcn::load(l, "video_tcn", cfg.feature_dim, cfg, false)?)
        } else {
            None
        };
        let resnet = if v.uses_video() && cfg.input_mode == InputMode::Frames {
            Some(ResNet::load(l, cfg)?)
        } else {
            None
        };
        let arms = if v == Variant::TcnKvNoSplit {
            vec![("k", Arm::load(l, "kin", 2 * cfg.arm_dim, cfg)?)]
        } else if v.uses_kinematics() {
            vec![
                ("k_left", Arm::load(l, "left", cfg.arm_dim, cfg)?),
                ("k_right", Arm::load(l, "right", cfg.arm_dim, cfg)?),
            ]
        } else {
            Vec::new()
        };
        let graph = Graph::load(l, cfg)?;
        let head_in = v.head_nodes() * cfg.hidden;
        Ok(Member {
            video_tcn,
            resnet,
            arms,
            graph,
            fc_w: l.upload("fc.weight", &[cfg.num_classes, head_in])?,
            fc_b: l.upload("fc.bias", &[cfg.num_classes])?,
        })
    }
}

impl Session {
    /// Upload `weights` to `ctx` (once), checking each tensor against the config as it is
    /// taken and refusing tensors nothing takes; build the relation weights from their bases.
    pub fn new(ctx: Context, weights: &Weights) -> Result<Session> {
        let meta = weights.meta.clone();
        // What `WeightsMeta::parse` refuses, checked again for metadata built by hand.
        if let Some(m) = meta
            .members_problem()
            .or_else(|| meta.speeds_problem())
            .or_else(|| meta.delays_problem())
        {
            return Err(Error::file(&weights.path, m));
        }
        let l = TensorLoader::new(&ctx, weights);
        let members = (0..meta.members)
            .map(|i| {
                l.member(i);
                Member::load(&l, &meta.model)
            })
            .collect::<Result<Vec<_>>>()?;
        l.finish()?;
        let runs = members.len() * meta.speeds.len();
        let delay = meta
            .delay_within(None)
            .map_err(|m| Error::file(&weights.path, m))?;
        let speeds = meta.speeds.len();
        let pools = Pools {
            inputs: (0..speeds).map(|_| BufferPool::default()).collect(),
            work: BufferPool::default(),
            kept: (0..runs).map(|_| BufferPool::default()).collect(),
        };
        Ok(Session {
            ctx,
            meta,
            weights_path: weights.path.clone(),
            id: crate::gpu::tensor::next_id(),
            members,
            pools: async_lock::Mutex::new(pools),
            step_weights: std::sync::OnceLock::new(),
            delay,
        })
    }

    /// Label with the delay filter for a latency budget of `seconds`: the longest the model
    /// offers within it (`WeightsMeta::delay_within`). Streams made after it take it too.
    pub fn set_delay(&mut self, seconds: f64) -> Result<()> {
        self.delay = self
            .meta
            .delay_within(Some(seconds))
            .map_err(|m| Error::usage(format!("{}: {m}", self.weights_path)))?;
        Ok(())
    }

    /// The delay filter this session labels with, if any.
    pub fn delay(&self) -> Option<&DelayFilter> {
        self.delay.as_ref()
    }

    /// The model of a session that holds one (an ensemble's first member: all share the
    /// config).
    pub(crate) fn only(&self) -> &Member {
        &self.members[0]
    }

    /// Its model, or an ensemble's members.
    pub(crate) fn members(&self) -> &[Member] {
        &self.members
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

    /// [`Session::run`] as a future: the way to run in a browser. Runs of one session that
    /// overlap wait for each other (they share the buffer pool).
    pub async fn run_async(&self, inputs: &Inputs) -> Result<Outputs> {
        self.run_inner(inputs, false).await
    }

    #[cfg(not(target_arch = "wasm32"))]
    /// ResNet-18 features u_t of `t` frames (`[t, 3, S, S]`, normalised) of a frames-mode
    /// model, read back as `[t, feature_dim]`.
    pub fn frame_features(&self, frames: &[f32], t: usize) -> Result<Vec<f32>> {
        let net = self.only().resnet.as_ref().ok_or_else(|| {
            Error::usage("this model has no ResNet-18 (it is not a frames-mode model)")
        })?;
        let s = self.meta.model.image_size;
        if t == 0 || frames.len() != t * 3 * s * s {
            return Err(Error::usage(format!(
                "{} frame values for {t} frames of 3x{s}x{s}",
                frames.len()
            )));
        }
        let mut pools = pollster::block_on(self.pools.lock());
        pools.inputs[0].begin();
        let u = net.features(&self.ctx, &mut pools.inputs[0], frames, t, &self.meta.model)?;
        self.ctx.read(&u)
    }

    /// One inference; non-finite logits or probabilities are an error naming the first
    /// intermediate (in graph order) and sample where they appear, found by running again with
    /// every intermediate read back, which costs nothing unless the outputs are bad.
    async fn run_inner(&self, x: &Inputs, keep_all: bool) -> Result<Outputs> {
        self.check_inputs(x)?;
        let (out, finite, first) = self.infer(x, keep_all).await?;
        if finite {
            return Ok(out);
        }
        let first = if keep_all {
            first
        } else {
            self.infer(x, true).await?.2
        };
        let (name, sample) = first.unwrap_or(("logits".into(), 0));
        Err(Error::file(
            &self.weights_path,
            format!(
                "the model's outputs are not finite (NaN or infinity): they first appear in \
                 '{name}' at sample {sample}, where the weights overflow float32 on these inputs"
            ),
        ))
    }

    /// The inference itself, whether the model's outputs are finite (every row, before a
    /// look-ahead drops the first), and the first of what it read back (intermediates with
    /// `keep_all`, in graph order, then the logits) holding a non-finite value, with its sample.
    async fn infer(
        &self,
        x: &Inputs,
        keep_all: bool,
    ) -> Result<(Outputs, bool, Option<(String, usize)>)> {
        // Held until the read-back is done, so that two runs never share buffers.
        let mut pools = self.pools.lock().await;
        let mut rec = Recorder::new(&self.ctx);
        let cfg = &self.meta.model;
        let several = self.members.len() * self.meta.speeds.len() > 1;
        let (mut keep, mut member_logits) = (Vec::new(), Vec::new());
        let runs = std::iter::once((x, None)).chain(x.speeds.iter().map(|r| (&r.inputs, Some(r))));
        let Pools {
            inputs,
            work,
            kept: apart,
        } = &mut *pools;
        for p in inputs.iter_mut().chain(apart.iter_mut()) {
            p.begin();
        }
        work.begin();
        // Every member at every speed recorded into the one encoder; a run at another speed
        // gives its logits at the trial's samples, gathered.
        for (s, ((run, speed), input_pool)) in runs.zip(inputs.iter_mut()).enumerate() {
            let inputs = self.upload_inputs(input_pool, run)?;
            let nearest = match speed {
                Some(r) => {
                    let index: Vec<u32> = r.nearest.iter().map(|&i| i as u32).collect();
                    let at = input_pool.get_u32(&self.ctx, "speed.nearest", &[x.t])?;
                    self.ctx.write_u32(&at, &index)?;
                    Some(at)
                }
                None => None,
            };
            for (i, m) in self.members.iter().enumerate() {
                let pool = match keep_all {
                    true => &mut apart[s * self.members.len() + i],
                    false => &mut *work,
                };
                let mut kept = Vec::new();
                let nodes = m.encode_nodes(&mut rec, pool, &inputs, cfg, &mut kept)?;
                let feat = concat_nodes(&mut rec, pool, &nodes)?;
                let feat = m.encode_graph(&mut rec, pool, &feat, nodes.len(), &mut kept)?;
                let own = format!("logits.{s}.{i}");
                let mut logits = m.encode_logits(&mut rec, pool, &feat, cfg, &own)?;
                if several {
                    kept.push(("logits".into(), logits.clone()));
                }
                if let Some(index) = &nearest {
                    let name = format!("speed.logits.{s}.{i}");
                    let at = pool.lease(&self.ctx, &name, &[x.t, cfg.num_classes])?;
                    layout::gather_rows(&mut rec, &logits, index, &at)?;
                    logits = at;
                }
                let prefix = match s {
                    _ if !several => String::new(),
                    0 => format!("member{i}."),
                    _ => format!("member{i}.speed{s}."),
                };
                // Kept to the end only to be read back: otherwise their leases end here.
                let t = run.t;
                if keep_all {
                    keep.extend(
                        kept.into_iter()
                            .map(|(n, k)| (format!("{prefix}{n}"), k, t)),
                    );
                }
                member_logits.push(logits);
            }
        }
        let head = self.encode_head(&mut rec, &mut pools.work, &member_logits)?;
        let mut read: Vec<&Tensor> = vec![&head.logits, &head.probs, &head.labels];
        if keep_all {
            read.extend(keep.iter().map(|(_, k, _)| k));
        }
        let mut back = rec.finish_read_async(&read).await?.into_iter();
        let mut next = || back.next().expect("one read-back per tensor read");
        let (logits, probs, labels) = (next().into_f32()?, next().into_f32()?, next().into_u32()?);
        let kept: Vec<(String, Vec<f32>)> = keep
            .iter()
            .map(|(n, _, _)| n.clone())
            .zip(back)
            .map(|(n, v)| Ok((n, v.into_f32()?)))
            .collect::<Result<_>>()?;
        // Each with the samples of its run (a run at another speed has its own).
        let in_order = kept
            .iter()
            .zip(&keep)
            .map(|((n, v), (_, _, t))| (n.as_str(), v.as_slice(), *t));
        let first_bad = std::iter::once(("logits", logits.as_slice(), x.t));
        let first_bad = in_order.chain(first_bad).find_map(|(name, v, t)| {
            let i = v.iter().position(|x| !x.is_finite())?;
            Some((name.to_string(), i / (v.len() / t).max(1)))
        });
        let finite = logits.iter().chain(&probs).all(|v| v.is_finite());
        let classes = self.meta.model.num_classes;
        // A model with a look-ahead labels sample j from its output j + future.
        let (logits, probs, labels) = match self.meta.model.future {
            0 => (logits, probs, labels),
            f => (
                delay::look_ahead(&logits, classes, f),
                delay::look_ahead(&probs, classes, f),
                delay::look_ahead(&labels, 1, f),
            ),
        };
        let labels: Vec<usize> = labels.into_iter().map(|l| l as usize).collect();
        // The probabilities stay the model's; only the labels are merged.
        let labels = match (self.meta.min_segment, &self.delay) {
            (k @ 2.., _) => segments::merge_short(&labels, &probs, classes, k),
            (_, Some(f)) if !f.is_identity() => f.labels(&probs, classes),
            _ => labels,
        };
        let out = Outputs {
            t: x.t,
            classes,
            logits,
            probs,
            labels,
            intermediates: kept.into_iter().collect(),
        };
        Ok((out, finite, first_bad))
    }

    /// The head's outputs from each member's logits `[T, C]`: softmax and argmax per sample;
    /// for an ensemble, of its logits (the log of the members' mean probabilities).
    fn encode_head(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        member_logits: &[Tensor],
    ) -> Result<Head> {
        let side = match member_logits {
            [one] => one.clone(),
            all => {
                let (t, c) = (all[0].shape()[0], self.meta.model.num_classes);
                let side = pool.lease(rec.ctx(), "ensemble.members", &[t, all.len() * c])?;
                layout::concat_cols(rec, &all.iter().collect::<Vec<_>>(), &side)?;
                side
            }
        };
        self.encode_head_side(rec, pool, &side, member_logits.len())
    }

    /// The head of `members` members' logits side by side, `side [T, members * C]`.
    fn encode_head_side(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        side: &Tensor,
        members: usize,
    ) -> Result<Head> {
        let ctx = rec.ctx();
        let t = side.shape()[0];
        let c = self.meta.model.num_classes;
        let logits = match members {
            1 => side.clone(),
            _ => {
                let logits = pool.lease(ctx, "ensemble.logits", &[t, c])?;
                let stats = pool.lease(ctx, "ensemble.stats", &[t, 2 * members])?;
                head::ensemble_logits(rec, side, members, &stats, &logits)?;
                logits
            }
        };
        let probs = pool.lease(ctx, "probs", &[t, c])?;
        let labels = pool.lease_u32(ctx, "labels", &[t])?;
        head::softmax_argmax(rec, &logits, &probs, &labels)?;
        Ok(Head {
            logits,
            probs,
            labels,
        })
    }

    /// Every member's graph and head stacked for the stream's tail (`kernels::graph_step`).
    pub(crate) fn step_tail(&self, rec: &mut Recorder) -> Result<graph_step::StepTail> {
        let members = self.members();
        let tails: Vec<_> = (members.iter())
            .map(|m| graph_step::MemberTail {
                layers: m.graph.as_ref().map_or_else(Vec::new, |g| g.layers()),
                fc_w: &m.fc_w,
                fc_b: &m.fc_b,
            })
            .collect();
        let graph = members[0].graph.as_ref().map(|g| g.buffers());
        let nodes = self.meta.model.variant.head_nodes();
        graph_step::step_tail(rec, graph, nodes, &tails, "stream.tail")
    }
}

impl Member {
    /// The graph's node features, each `[T, hidden]`: video (the ED-TCN over u_t), then the
    /// arm branches.
    fn encode_nodes(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        inputs: &NodeInputs,
        cfg: &ModelConfig,
        keep: &mut Vec<(String, Tensor)>,
    ) -> Result<Vec<Tensor>> {
        let mut nodes = Vec::new();
        if let (Some(u), Some(vt)) = (&inputs.video, &self.video_tcn) {
            let s = vt.encode_time_major(rec, pool, "video", u, cfg)?;
            keep.push(("u".into(), u.clone()));
            keep.push(("s".into(), s.clone()));
            nodes.push(s);
        }
        for ((name, arm), input) in self.arms.iter().zip(&inputs.arms) {
            let k = arm.encode(rec, pool, name, input, cfg)?;
            keep.push((name.to_string(), k.clone()));
            nodes.push(k);
        }
        Ok(nodes)
    }

    /// The `nodes` nodes side by side, `feat [T, nodes * hidden]` ([`concat_nodes`]), through
    /// the graph network if the variant has one.
    fn encode_graph(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        feat: &Tensor,
        nodes: usize,
        keep: &mut Vec<(String, Tensor)>,
    ) -> Result<Tensor> {
        match &self.graph {
            Some(g) if g.nodes() != nodes => Err(Error::usage(format!(
                "the graph has {} nodes, the model computed {nodes}",
                g.nodes(),
            ))),
            Some(g) => g.encode(rec, pool, feat, keep),
            None => Ok(feat.clone()),
        }
    }

    /// The linear head's logits `[T, C]`, in the pool's buffer `name`.
    fn encode_logits(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        feat: &Tensor,
        cfg: &ModelConfig,
        name: &str,
    ) -> Result<Tensor> {
        let logits = pool.lease(rec.ctx(), name, &[feat.shape()[0], cfg.num_classes])?;
        matmul::linear(rec, feat, &self.fc_w, Some(&self.fc_b), false, &logits)?;
        Ok(logits)
    }
}

/// A member's nodes `[T, hidden]` side by side, `[T, nodes * hidden]` (the one node itself).
fn concat_nodes(rec: &mut Recorder, pool: &mut BufferPool, nodes: &[Tensor]) -> Result<Tensor> {
    let [t, h] = nodes[0].dims::<2>("nodes")?;
    if nodes.len() == 1 {
        return Ok(nodes[0].clone());
    }
    let cat = pool.lease(rec.ctx(), "nodes", &[t, nodes.len() * h])?;
    layout::concat_cols(rec, &nodes.iter().collect::<Vec<_>>(), &cat)?;
    Ok(cat)
}
