//! Online recognition: a [`Stream`] takes one sample at a time (the video feature vector or
//! frame and both arms' kinematics at that time) and returns the samples whose labels became
//! final, equal to what [`Session::run`] gives for them. A zero-delay causal model's output at
//! t depends on no later input, so every push returns its own sample's label. A causal model
//! without zero delay pools each level's steps (2i, 2i + 1), so its bottleneck step g waits for
//! sample 8g + 7 (with three levels): a push that completes a group of 8 returns the group's 8
//! labels, the others none, and [`Stream::finish`] returns the last, partial group's when the
//! input ends.
//!
//! The model's state lives on the GPU: each temporal convolution keeps a ring buffer of the
//! recent inputs it reads (at its level's rate; a decoder level reads its source at half its
//! rate, which is the nearest upsampling), each encoder level the last two outputs it pools,
//! and each LSTM its h and c (an LSTM at an ED-TCN's bottleneck steps at the bottleneck's
//! rate). A push records only the steps due at that time (level l of an encoder runs every 2^l
//! samples), so its work is the model's per-sample cost (a group's decoder steps at once, for a
//! delayed model), its dispatches are bounded, and it reads back only the labels that became
//! final.

use crate::config::InputMode;
use crate::error::{Error, Result};
use crate::gpu::{BufferPool, Recorder};
use crate::kernels::{elementwise, head, layout, matmul};
use crate::model::delay::Delayed;
use crate::model::Session;

mod state;

pub(crate) use state::StepWeights;
use state::{ArmState, BesideLstm, LstmState, TcnState};

/// One sample pushed into a stream, at the model's sample rate, inputs as in
/// [`crate::trial::Inputs`]: the video feature vector `[feature_dim]` (or frame `[3, S, S]`),
/// each arm's z-scored inputs `[arm_dim]`.
#[derive(Debug, Clone, Copy)]
pub struct Sample<'a> {
    pub video: Option<&'a [f32]>,
    pub left: Option<&'a [f32]>,
    pub right: Option<&'a [f32]>,
}

impl<'a> Sample<'a> {
    /// Sample `t` of a whole trial's inputs.
    pub fn of(x: &'a crate::trial::Inputs, t: usize) -> Sample<'a> {
        use crate::trial::Video;
        let part = |v: &'a [f32]| {
            let n = v.len() / x.t.max(1);
            &v[t * n..(t + 1) * n]
        };
        Sample {
            video: match &x.video {
                Some(Video::Features(f)) | Some(Video::Frames(f)) => Some(part(f)),
                None => None,
            },
            left: x.left.as_deref().map(part),
            right: x.right.as_deref().map(part),
        }
    }
}

/// A sample whose label is final.
#[derive(Debug, Clone, PartialEq)]
pub struct Final {
    /// Index of the sample in the stream (since the last reset).
    pub sample: usize,
    pub label: usize,
    pub logits: Vec<f32>,
    pub probs: Vec<f32>,
}

impl crate::trial::Outputs {
    /// A stream's final labels, in sample order, as one trial's outputs (for
    /// [`crate::report::Prediction::from_outputs`]: what an offline run of it would give, for a
    /// zero-delay or delayed causal model alike).
    pub fn from_finals(finals: &[Final], classes: usize) -> Self {
        Self {
            t: finals.len(),
            classes,
            logits: finals.iter().flat_map(|f| f.logits.clone()).collect(),
            probs: finals.iter().flat_map(|f| f.probs.clone()).collect(),
            labels: finals.iter().map(|f| f.label).collect(),
            intermediates: Default::default(),
        }
    }
}

/// A streaming recognition over one [`Session`]: its state on the GPU, the count of samples.
pub struct Stream {
    /// Which session's weights this state belongs to.
    session: u64,
    t: usize,
    /// Samples whose labels a push makes final together: 1 at zero delay, else 2^levels (the
    /// bottleneck's period).
    group: usize,
    /// Set by [`Stream::finish`]: the input has ended, and pushes are refused until a reset.
    finished: bool,
    video: Option<TcnState>,
    arms: Vec<ArmState>,
    pool: BufferPool,
    /// The session's delay filter, holding each final until the samples it reads have come.
    delayed: Option<Delayed>,
}

impl Session {
    /// A new stream over this session's weights. The model must be causal: a 'same' ED-TCN
    /// sees about 35 s ahead. A zero-delay one returns each sample's label at its push, a
    /// delayed one a group's at the group's last sample ([`Stream::decision_delay`]).
    pub fn stream(&self) -> Result<Stream> {
        let cfg = &self.meta.model;
        if !cfg.causal {
            return Err(Error::usage(format!(
                "{}: streaming needs a causal model, this is an offline model (its 'same' \
                 convolutions see into the future); train one with `python -m tools train \
                 --causal --zero-delay`",
                self.weights_path
            )));
        }
        if self.step_weights.get().is_none() {
            // Two threads may both build them: one set is kept, the other dropped.
            let _ = self.step_weights.set(StepWeights::new(self)?);
        }
        let ctx = &self.ctx;
        let group = if cfg.zero_delay {
            1
        } else {
            1 << cfg.encoder.len()
        };
        let video = match &self.only().video_tcn {
            Some(net) => Some(TcnState::new(
                ctx,
                "stream.video",
                net,
                cfg.feature_dim,
                cfg.kernel,
                group,
            )?),
            None => None,
        };
        let mut arms = Vec::new();
        for (name, arm) in &self.only().arms {
            let n = |s: &str| format!("stream.{name}.{s}");
            let lstm = match &arm.lstm {
                Some(w) => Some(BesideLstm {
                    state: LstmState::new(ctx, &n("lstm"), arm.input, w.hidden)?,
                    rows: match group {
                        1 => None,
                        _ => Some(ctx.zeros(&n("lstm.rows"), &[group, w.hidden])?),
                    },
                    k: ctx.zeros(&n("k"), &[group, cfg.hidden])?,
                }),
                None => None,
            };
            arms.push(ArmState {
                tcn: TcnState::new(ctx, &n("tcn"), &arm.tcn, arm.input, cfg.kernel, group)?,
                lstm,
            });
        }
        let mut st = Stream {
            session: self.id,
            t: 0,
            group,
            finished: false,
            video,
            arms,
            pool: BufferPool::default(),
            delayed: self
                .delay()
                .filter(|f| !f.is_identity())
                .map(|f| Delayed::new(*f, cfg.num_classes)),
        };
        st.warm_up(self)?;
        Ok(st)
    }
}

impl Session {
    /// A new stream whose delay filter is the one for a latency budget of `seconds`
    /// (`WeightsMeta::delay_within`), whatever the session's: streams of one model with other
    /// budgets.
    pub fn stream_with_delay(&self, seconds: f64) -> Result<Stream> {
        let f = self
            .meta
            .delay_within(Some(seconds))
            .map_err(|m| Error::usage(format!("{}: {m}", self.weights_path)))?;
        let mut st = self.stream()?;
        st.delayed = f
            .filter(|f| !f.is_identity())
            .map(|f| Delayed::new(f, self.meta.model.num_classes));
        Ok(st)
    }
}

impl Stream {
    /// Samples pushed since the stream began or was last reset.
    pub fn samples(&self) -> usize {
        self.t
    }

    /// The most samples after sample t that its label waits for: the rest of its group at
    /// most (0 at zero delay, 7 with three levels), plus the delay filter's look-ahead.
    pub fn decision_delay(&self) -> usize {
        self.group - 1 + self.delayed.as_ref().map_or(0, |d| d.filter().lookahead)
    }

    /// The delay filter this stream labels with (none for a filter that changes nothing).
    pub fn delay_filter(&self) -> Option<&crate::model::DelayFilter> {
        self.delayed.as_ref().map(|d| d.filter())
    }

    /// Whether [`Stream::finish`] has been called since the stream began or was last reset.
    pub fn is_finished(&self) -> bool {
        self.finished
    }

    /// Pushes of zeros up to t = 2^(levels + 1) + group - 1, then a reset: every pipeline is
    /// compiled and every bind group made before the first real sample, whose latency then is
    /// a sample's, not a compiler's (a parameter block that grows drops no storage bind group,
    /// so one cycle is enough). By then each level has run at
    /// every phase it has, and each LSTM (even one at the bottleneck, which steps every
    /// 2^levels samples, at a group's last sample for a delayed model) has taken its first step
    /// and read each copy of its state.
    #[cfg(not(target_arch = "wasm32"))]
    fn warm_up(&mut self, s: &Session) -> Result<()> {
        let cfg = &s.meta.model;
        let pushes = (2 << cfg.encoder.len()) + self.group;
        let n = match cfg.input_mode {
            InputMode::Features => cfg.feature_dim,
            InputMode::Frames => 3 * cfg.image_size * cfg.image_size,
        };
        let (video, arm) = (vec![0.0; n], vec![0.0; cfg.arm_dim]);
        let zero = Sample {
            video: Some(&video),
            left: Some(&arm),
            right: Some(&arm),
        };
        for _ in 0..pushes {
            self.push(s, &zero)?;
        }
        self.reset();
        Ok(())
    }

    /// In a browser the pipelines compile on the first pushes instead.
    #[cfg(target_arch = "wasm32")]
    fn warm_up(&mut self, _: &Session) -> Result<()> {
        Ok(())
    }

    /// Start again at sample 0, as if the stream were new (the rings' old contents are never
    /// read: a step reads only what was written since).
    pub fn reset(&mut self) {
        self.t = 0;
        self.finished = false;
        if let Some(d) = &mut self.delayed {
            d.reset();
        }
    }

    fn check(&self, s: &Session, x: &Sample) -> Result<()> {
        let cfg = &s.meta.model;
        self.check_session(s)?;
        if self.finished {
            return Err(Error::usage(format!(
                "sample {}: the stream has finished (its input ended); reset it to start again",
                self.t
            )));
        }
        let want = |what: &str, v: Option<&[f32]>, n: usize| -> Result<()> {
            match v {
                None => Err(Error::usage(format!(
                    "sample {}: variant {} needs {what}",
                    self.t,
                    cfg.variant.name()
                ))),
                Some(v) if v.len() != n => Err(Error::usage(format!(
                    "sample {}: {what} has {} values, expected {n}",
                    self.t,
                    v.len()
                ))),
                Some(v) if v.iter().any(|x| !x.is_finite()) => Err(Error::usage(format!(
                    "sample {}: {what} contains NaN or infinity",
                    self.t
                ))),
                Some(_) => Ok(()),
            }
        };
        if cfg.variant.uses_video() {
            let n = match cfg.input_mode {
                InputMode::Features => cfg.feature_dim,
                InputMode::Frames => 3 * cfg.image_size * cfg.image_size,
            };
            want("video", x.video, n)?;
        }
        if cfg.variant.uses_kinematics() {
            want("left-arm kinematics", x.left, cfg.arm_dim)?;
            want("right-arm kinematics", x.right, cfg.arm_dim)?;
        }
        Ok(())
    }

    fn check_session(&self, s: &Session) -> Result<()> {
        if self.session != s.id {
            return Err(Error::usage("this stream belongs to another session"));
        }
        Ok(())
    }

    /// Push the next sample (blocking; native only).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn push(&mut self, s: &Session, x: &Sample) -> Result<Vec<Final>> {
        pollster::block_on(self.push_async(s, x))
    }

    /// Push the next sample: one submit (plus one per ResNet-18 frame in frames mode), and one
    /// read-back of the labels that became final, if any. Returns those samples: the new one at
    /// zero delay; for a delayed model its group's, at the group's last sample, else none.
    pub async fn push_async(&mut self, s: &Session, x: &Sample<'_>) -> Result<Vec<Final>> {
        self.check(s, x)?;
        let (ctx, cfg, t) = (&s.ctx, &s.meta.model, self.t);
        let steps = s.step_weights.get().expect("made by Session::stream");
        let (delayed, g) = (self.group > 1, self.group);
        // The samples this push makes final: t itself, or at the end of a group all of it.
        let first = match delayed {
            false => Some(t),
            true => ((t + 1) % g == 0).then(|| t + 1 - g),
        };
        let mut rec = Recorder::new(ctx);
        if let (Some(state), Some(net), Some(w)) = (&self.video, &s.only().video_tcn, &steps.video)
        {
            let v = x.video.expect("checked");
            match (&s.only().resnet, cfg.input_mode) {
                (Some(resnet), InputMode::Frames) => {
                    let u = resnet.features(ctx, &mut self.pool, v, 1, cfg)?;
                    let r = &state.enc_rings[0];
                    rec.copy_into(&u, &r.buf, r.row(t))?;
                }
                _ => state.input(ctx, t, v)?,
            }
            state.encode(&mut rec, net, w, t, delayed)?;
        }
        for (((name, arm), state), w) in s.only().arms.iter().zip(&self.arms).zip(&steps.arms) {
            let input = match (*name, x.left, x.right) {
                ("k", Some(l), Some(r)) => [l, r].concat(),
                ("k_left", Some(l), _) => l.to_vec(),
                (_, _, Some(r)) => r.to_vec(),
                _ => return Err(Error::usage(format!("no kinematics for branch {name}"))),
            };
            state.tcn.input(ctx, t, &input)?;
            state.tcn.encode(&mut rec, &arm.tcn, w, t, delayed)?;
            if let (Some(beside), Some(lstm_w)) = (&state.lstm, &arm.lstm) {
                ctx.write(&beside.state.x, &input)?;
                beside.state.step(&mut rec, lstm_w, t)?;
                if let Some(rows) = &beside.rows {
                    rec.copy_into(&beside.state.y, rows, (t % g) * lstm_w.hidden)?;
                }
            }
        }
        // The steps are recorded: the state on the GPU is a sample on whether or not the
        // read-back below succeeds, so the count is too.
        self.t += 1;
        let finals = match first {
            Some(first) => self.finals(s, rec, first, t + 1).await?,
            None => rec.submit().map(|_| Vec::new())?,
        };
        self.filtered(finals)
    }

    /// The model's finals through the delay filter, if the session has one: those it has
    /// decided.
    fn filtered(&mut self, finals: Vec<Final>) -> Result<Vec<Final>> {
        match &mut self.delayed {
            Some(d) => finals
                .into_iter()
                .filter_map(|f| d.push(f).transpose())
                .collect(),
            None => Ok(finals),
        }
    }

    /// The input has ended: the labels a delayed model still owes, those of the last group
    /// if the input ended part way through it (none at zero delay). The offline model runs
    /// each level at its real length, pooling a level's last output alone where the length is
    /// odd; this does the same, so the stream's labels are [`Session::run`]'s on the samples
    /// pushed. Pushes are refused after it until a [`Stream::reset`]; a second call returns
    /// nothing.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn finish(&mut self, s: &Session) -> Result<Vec<Final>> {
        pollster::block_on(self.finish_async(s))
    }

    /// [`Stream::finish`] as a future.
    pub async fn finish_async(&mut self, s: &Session) -> Result<Vec<Final>> {
        self.check_session(s)?;
        let (t, g) = (self.t, self.group);
        let owed = !self.finished && t % g != 0;
        self.finished = true;
        let mut out = match owed {
            true => self.finish_group(s, t).await?,
            false => Vec::new(),
        };
        out = self.filtered(out)?;
        if let Some(d) = &mut self.delayed {
            out.extend(d.finish());
        }
        Ok(out)
    }

    /// The last, partial group of a delayed model.
    async fn finish_group(&mut self, s: &Session, t: usize) -> Result<Vec<Final>> {
        let g = self.group;
        let steps = s.step_weights.get().expect("made by Session::stream");
        let mut rec = Recorder::new(&s.ctx);
        if let (Some(state), Some(net), Some(w)) = (&self.video, &s.only().video_tcn, &steps.video)
        {
            state.encode_rest(&mut rec, net, w, t)?;
        }
        for ((arm, state), w) in s.only().arms.iter().zip(&self.arms).zip(&steps.arms) {
            state.tcn.encode_rest(&mut rec, &arm.1.tcn, w, t)?;
        }
        self.finals(s, rec, t - t % g, t).await
    }

    /// Record the decoder steps of samples `first..end` (one group at most), the fusion and
    /// the head over the group's rows, read them back and return those samples'. A group cut
    /// short by the end of the input leaves its other rows as they were: they are computed
    /// and read back (each row on its own, so they touch no other) but not returned.
    async fn finals(
        &mut self,
        s: &Session,
        mut rec: Recorder<'_>,
        first: usize,
        end: usize,
    ) -> Result<Vec<Final>> {
        let (ctx, cfg, g) = (&s.ctx, &s.meta.model, self.group);
        let steps = s.step_weights.get().expect("made by Session::stream");
        let mut nodes = Vec::new();
        if let (Some(state), Some(net), Some(w)) = (&self.video, &s.only().video_tcn, &steps.video)
        {
            for t in first..end {
                state.decode(&mut rec, net, w, t, t - first)?;
            }
            nodes.push(state.out.clone());
        }
        for ((arm, state), w) in s.only().arms.iter().zip(&self.arms).zip(&steps.arms) {
            for t in first..end {
                state.tcn.decode(&mut rec, &arm.1.tcn, w, t, t - first)?;
            }
            match &state.lstm {
                Some(beside) => {
                    let y = match &beside.rows {
                        Some(rows) => rows.clone(),
                        None => beside.state.y.reshaped(&[1, cfg.hidden])?,
                    };
                    elementwise::average(&mut rec, &state.tcn.out, &y, &beside.k)?;
                    nodes.push(beside.k.clone());
                }
                None => nodes.push(state.tcn.out.clone()),
            }
        }
        let h = cfg.hidden;
        let feat = if nodes.len() == 1 {
            nodes[0].clone()
        } else {
            let cat = self.pool.get(ctx, "stream.nodes", &[g, nodes.len() * h])?;
            layout::concat_cols(&mut rec, &nodes.iter().collect::<Vec<_>>(), &cat)?;
            cat
        };
        let feat = match &s.only().graph {
            Some(graph) => graph.encode(&mut rec, &mut self.pool, &feat, &mut Vec::new())?,
            None => feat,
        };
        let c = cfg.num_classes;
        let logits = self.pool.get(ctx, "stream.logits", &[g, c])?;
        matmul::linear(
            &mut rec,
            &feat,
            &s.only().fc_w,
            Some(&s.only().fc_b),
            false,
            &logits,
        )?;
        let probs = self.pool.get(ctx, "stream.probs", &[g, c])?;
        let labels = self.pool.get_u32(ctx, "stream.labels", &[g])?;
        head::softmax_argmax(&mut rec, &logits, &probs, &labels)?;
        let mut back = rec.finish_read_async(&[&logits, &probs, &labels]).await?;
        let labels = back.pop().expect("three read-backs").into_u32()?;
        let probs = back.pop().expect("three read-backs").into_f32()?;
        let logits = back.pop().expect("three read-backs").into_f32()?;
        let mut out = Vec::with_capacity(end - first);
        for (row, sample) in (first..end).enumerate() {
            let label = labels[row] as usize;
            let probs = probs[row * c..(row + 1) * c].to_vec();
            let logits = logits[row * c..(row + 1) * c].to_vec();
            if !logits.iter().chain(&probs).all(|v| v.is_finite()) {
                return Err(Error::file(
                    &s.weights_path,
                    format!(
                        "the model's outputs at sample {sample} are not finite (NaN or infinity)"
                    ),
                ));
            }
            out.push(Final {
                sample,
                label,
                logits,
                probs,
            });
        }
        Ok(out)
    }
}

/// A whole trial through a fresh stream, sample by sample, then its end: what a live run
/// would have given.
#[cfg(not(target_arch = "wasm32"))]
pub fn stream_trial(s: &Session, inputs: &crate::trial::Inputs) -> Result<Vec<Final>> {
    let mut st = s.stream()?;
    let mut out = Vec::with_capacity(inputs.t);
    for t in 0..inputs.t {
        out.extend(st.push(s, &Sample::of(inputs, t))?);
    }
    out.extend(st.finish(s)?);
    Ok(out)
}
