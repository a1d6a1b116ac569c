//! A batch of streams over one session: the state of each on the GPU, a block per row (a
//! stream of one ensemble member), and the tick that advances any of them by one sample with
//! one dispatch per step for all (one submit, one read-back). A [`super::Stream`] is a batch of
//! one; [`super::Streams`] holds several. An ensemble's members step together, as a batch's
//! streams do, each row reading its member's block of the stacked weights; each member's graph
//! and linear head then take its rows, and the whole-trial run's head averages their
//! probabilities.

use super::state::{BatchState, LstmState};
use super::{Final, Sample};
use crate::config::InputMode;
use crate::error::{Error, Result};
use crate::gpu::{BufferPool, Recorder};
use crate::kernels::stream::{Place, StepTable};
use crate::kernels::{elementwise, graph_step};
use crate::model::delay::{Ahead, DelayFilter, Delayed};
use crate::model::{arm_input, input_problem, Session};

/// One stream of a batch: its count of samples and its delay filter.
struct Slot {
    t: usize,
    /// Set by a finish: the input has ended, and pushes are refused until a reset.
    finished: bool,
    /// The model's look-ahead (`model.future`), before the delay filter.
    ahead: Option<Ahead>,
    delayed: Option<Delayed>,
}

pub(super) struct Batch {
    /// Which session's weights this state belongs to.
    session: u64,
    /// Samples whose labels a tick makes final together per stream: 1 at zero delay, else
    /// 2^levels (the bottleneck's period; such a model streams alone).
    pub(super) group: usize,
    /// The model's look-ahead (`model.future`): a label is final that many samples late.
    pub(super) future: usize,
    state: BatchState,
    /// Members of the session's model (1 for one model): rows `m * streams..(m + 1) *
    /// streams` of the state are member m's.
    members: usize,
    pool: BufferPool,
    table: StepTable,
    slots: Vec<Slot>,
}

/// The finals of one tick: for each stream pushed (in push order), the samples whose labels
/// became final, or the error that ended that stream (its outputs were not finite: it is
/// finished, and a reset starts it again) while the others go on.
pub type Ticked = Vec<(usize, Result<Vec<Final>>)>;

impl Batch {
    /// A batch of `streams` new streams over `s`'s weights, labelling through `delay`.
    pub(super) fn new(s: &Session, streams: usize, delay: Option<DelayFilter>) -> Result<Batch> {
        let cfg = &s.meta.model;
        if !cfg.causal {
            return Err(Error::usage(format!(
                "{}: streaming needs a causal model, this is an offline model (its 'same' \
                 convolutions see into the future); train one with `python -m tools train \
                 --causal --zero-delay`",
                s.weights_path
            )));
        }
        let group = if cfg.zero_delay {
            1
        } else {
            1 << cfg.encoder.len()
        };
        if streams == 0 || (streams > 1 && group > 1) {
            return Err(Error::usage(match streams {
                0 => "a batch of streams needs at least one stream".to_string(),
                _ => format!(
                    "{}: batched streams need a zero-delay model; this causal model makes \
                     labels final in groups of {group}, so its streams run one at a time \
                     (Session::stream)",
                    s.weights_path
                ),
            }));
        }
        if s.step_weights.get().is_none() {
            // Two threads may both build them: one set is kept, the other dropped.
            let _ = s.step_weights.set(super::StepWeights::new(s)?);
        }
        let ctx = &s.ctx;
        let members = s.members().len();
        let (state, steps) = BatchState::new(s, streams, group)?;
        let slots = (0..streams)
            .map(|_| Slot {
                t: 0,
                finished: false,
                ahead: (cfg.future > 0).then(|| Ahead::new(cfg.future)),
                delayed: delay
                    .filter(|f| !f.is_identity())
                    .map(|f| Delayed::new(f, cfg.num_classes)),
            })
            .collect();
        let mut batch = Batch {
            session: s.id,
            group,
            future: cfg.future,
            state,
            members,
            pool: BufferPool::default(),
            table: StepTable::new(ctx, "stream.table", (streams, members), steps)?,
            slots,
        };
        batch.warm_up(s)?;
        Ok(batch)
    }

    pub(super) fn len(&self) -> usize {
        self.slots.len()
    }

    pub(super) fn samples(&self, b: usize) -> Result<usize> {
        Ok(self.slot(b)?.t)
    }

    pub(super) fn is_finished(&self, b: usize) -> Result<bool> {
        Ok(self.slot(b)?.finished)
    }

    /// The delay filter the streams label with (none for a filter that changes nothing).
    pub(super) fn delay_filter(&self) -> Option<&DelayFilter> {
        self.slots[0].delayed.as_ref().map(|d| d.filter())
    }

    /// Label every stream through `f` from now on.
    pub(super) fn set_delay(&mut self, f: Option<DelayFilter>, classes: usize) {
        for slot in &mut self.slots {
            slot.delayed = f
                .filter(|f| !f.is_identity())
                .map(|f| Delayed::new(f, classes));
        }
    }

    fn slot(&self, b: usize) -> Result<&Slot> {
        self.slots.get(b).ok_or_else(|| {
            Error::usage(format!(
                "stream {b}: the batch has {} streams",
                self.slots.len()
            ))
        })
    }

    /// Stream `b` starts again at sample 0, as if it were new (the rings' old contents are
    /// never read: a step reads only what was written since; its LSTMs' state is zeroed at its
    /// next push).
    pub(super) fn reset(&mut self, b: usize) -> Result<()> {
        self.slot(b)?;
        let slot = &mut self.slots[b];
        slot.t = 0;
        slot.finished = false;
        if let Some(a) = &mut slot.ahead {
            a.reset();
        }
        if let Some(d) = &mut slot.delayed {
            d.reset();
        }
        Ok(())
    }

    /// Ticks of zeros on every stream up to t = 2^(levels + 1) + group - 1 (and, in a batch,
    /// one with stream 0 left out), then a reset: every pipeline is compiled and every bind
    /// group made before the first real sample, whose latency then is a sample's, not a
    /// compiler's. By then each level has run at every phase it has, each LSTM (even one at
    /// the bottleneck, which steps every 2^levels samples, at a group's last sample for a
    /// delayed model) has taken its first step and read each copy of its state, and a step
    /// that some stream leaves has kept that stream's rows.
    #[cfg(not(target_arch = "wasm32"))]
    fn warm_up(&mut self, s: &Session) -> Result<()> {
        let cfg = &s.meta.model;
        let ticks = (2 << cfg.encoder.len()) + self.group;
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
        let all: Vec<(usize, Sample)> = (0..self.len()).map(|b| (b, zero)).collect();
        for _ in 0..ticks {
            pollster::block_on(self.tick(s, &all))?;
        }
        if self.len() > 1 {
            pollster::block_on(self.tick(s, &all[1..]))?;
        }
        for b in 0..self.len() {
            self.reset(b)?;
        }
        Ok(())
    }

    /// In a browser the pipelines compile on the first pushes instead.
    #[cfg(target_arch = "wasm32")]
    fn warm_up(&mut self, _: &Session) -> Result<()> {
        Ok(())
    }

    pub(super) fn check_session(&self, s: &Session) -> Result<()> {
        if self.session != s.id {
            return Err(Error::usage("this stream belongs to another session"));
        }
        Ok(())
    }

    /// Where a message about stream `b` starts: its sample, and which stream in a batch.
    fn at(&self, b: usize) -> String {
        let t = self.slots[b].t;
        match self.len() {
            1 => format!("sample {t}"),
            _ => format!("stream {b}, sample {t}"),
        }
    }

    fn check(&self, s: &Session, b: usize, x: &Sample) -> Result<()> {
        let cfg = &s.meta.model;
        if self.slot(b)?.finished {
            return Err(Error::usage(format!(
                "{}: the stream has finished (its input ended); reset it to start again",
                self.at(b)
            )));
        }
        let want = |what: &str, v: Option<&[f32]>, n: usize| -> Result<()> {
            match input_problem(cfg, what, v, 1, n) {
                Some(problem) => Err(Error::usage(format!("{}: {problem}", self.at(b)))),
                None => Ok(()),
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

    /// Push each stream's next sample (each stream at most once): one submit (plus one per
    /// ResNet-18 frame in frames mode) and one read-back of the labels that became final, for
    /// every stream pushed. Every sample is checked before anything is recorded, so a bad one
    /// advances no stream.
    pub(super) async fn tick(
        &mut self,
        s: &Session,
        pushes: &[(usize, Sample<'_>)],
    ) -> Result<Ticked> {
        self.check_session(s)?;
        if pushes.is_empty() {
            return Ok(Vec::new());
        }
        let mut ts: Vec<Option<usize>> = vec![None; self.len()];
        for (b, x) in pushes {
            self.check(s, *b, x)?;
            if ts[*b].replace(self.slots[*b].t).is_some() {
                return Err(Error::usage(format!(
                    "stream {b} is pushed twice in one tick"
                )));
            }
        }
        let (ctx, cfg, g) = (&s.ctx, &s.meta.model, self.group);
        self.pool.begin();
        // An earlier tick whose recording failed submitted none of its LSTM steps.
        self.settle_lstms(false);
        // A stream that starts again starts its LSTMs from zeros.
        for (b, _) in pushes.iter().filter(|(b, _)| self.slots[*b].t == 0) {
            self.zero(ctx, *b)?;
        }
        let mut rec = Recorder::new(ctx);
        self.table.clear();
        let steps = s.step_weights.get().expect("made by Batch::new");
        let st = &self.state;
        let member = &s.members()[0];
        if let (Some(state), Some(net), Some(w)) = (&st.video, &member.video_tcn, &steps.video) {
            for (b, x) in pushes {
                let (v, t) = (x.video.expect("checked"), self.slots[*b].t);
                match cfg.input_mode {
                    InputMode::Frames => {
                        // Each member's own ResNet-18, into its row of the ring at once: the
                        // next frame reuses `u`.
                        for (m, mm) in s.members().iter().enumerate() {
                            let resnet = mm.resnet.as_ref().expect("frames mode has a ResNet-18");
                            let u = resnet.features(ctx, &mut self.pool, v, 1, cfg)?;
                            let r = &state.enc_rings[0];
                            let mut copy = Recorder::new(ctx);
                            copy.copy_into(&u, &r.buf, r.at(m * self.len() + b, t))?;
                            copy.submit()?;
                        }
                    }
                    InputMode::Features => state.input(ctx, &self.rows_of(*b), t, v)?,
                }
            }
            state.encode(&mut rec, &mut self.table, (net, w), &ts, g > 1)?;
        }
        for (((name, arm), state), w) in member.arms.iter().zip(&st.arms).zip(&steps.arms) {
            for (b, x) in pushes {
                let input = arm_input(name, x.left, x.right, cfg.arm_dim)?;
                let (t, rows) = (self.slots[*b].t, self.rows_of(*b));
                state.tcn.input(ctx, &rows, t, &input)?;
                if let Some(beside) = &state.lstm {
                    for r in rows {
                        ctx.write_at(&beside.state.x, r * arm.input, &input)?;
                    }
                }
            }
            state
                .tcn
                .encode(&mut rec, &mut self.table, (&arm.tcn, &w.tcn), &ts, g > 1)?;
            if let (Some(beside), Some(lstm_w)) = (&state.lstm, &w.lstm) {
                let taken: Vec<_> = ts.iter().map(|t| t.map(|_| Place::default())).collect();
                let site = self.table.step("lstm", &taken)?;
                beside.state.step(&mut rec, &self.table, site, lstm_w)?;
                if let Some(rows) = &beside.rows {
                    let t = ts[0].expect("a delayed model streams alone");
                    rec.copy_into(&beside.state.y, rows, (t % g) * lstm_w.hidden)?;
                }
            }
        }
        // The steps are recorded: the state on the GPU is a sample on whether or not the
        // read-back below succeeds, so the counts are too.
        for (b, _) in pushes {
            self.slots[*b].t += 1;
        }
        // The samples this tick makes final per stream: t itself, or at the end of a group
        // all of it.
        let spans: Vec<Option<(usize, usize)>> = (ts.iter())
            .map(|t| t.and_then(|t| (g == 1 || (t + 1) % g == 0).then(|| (t + 1 - g, t + 1))))
            .collect();
        let mut finals = match spans.iter().any(Option::is_some) {
            true => self.finals(s, rec, &spans).await?,
            false => {
                self.table.upload(ctx)?;
                self.settle_lstms(true);
                rec.submit()?;
                (0..self.len()).map(|_| Ok(Vec::new())).collect()
            }
        };
        let mut out = Vec::with_capacity(pushes.len());
        for (b, _) in pushes {
            let got = std::mem::replace(&mut finals[*b], Ok(Vec::new()));
            let got = got.and_then(|f| self.filtered(*b, f));
            if got.is_err() {
                self.slots[*b].finished = true;
            }
            out.push((*b, got));
        }
        Ok(out)
    }

    /// Every LSTM's steps recorded since the last settle: submitted, or given up.
    fn settle_lstms(&self, submitted: bool) {
        for l in self.lstms() {
            l.settle(submitted);
        }
    }

    fn lstms(&self) -> impl Iterator<Item = &LstmState> {
        let st = &self.state;
        let tcns = st.video.iter().chain(st.arms.iter().map(|a| &a.tcn));
        let mids = tcns.filter_map(|t| t.mid.as_ref());
        mids.chain(
            st.arms
                .iter()
                .filter_map(|a| a.lstm.as_ref().map(|b| &b.state)),
        )
    }

    /// Stream `b`'s row of each member.
    fn rows_of(&self, b: usize) -> Vec<usize> {
        (0..self.members).map(|m| m * self.len() + b).collect()
    }

    fn zero(&self, ctx: &crate::gpu::Context, b: usize) -> Result<()> {
        let (st, rows) = (&self.state, self.rows_of(b));
        if let Some(v) = &st.video {
            v.zero(ctx, &rows)?;
        }
        for arm in &st.arms {
            arm.tcn.zero(ctx, &rows)?;
            if let Some(beside) = &arm.lstm {
                beside.state.zero(ctx, &rows)?;
            }
        }
        Ok(())
    }

    /// Stream `b`'s finals through the model's look-ahead and its delay filter, if it has
    /// them: those decided.
    fn filtered(&mut self, b: usize, finals: Vec<Final>) -> Result<Vec<Final>> {
        let finals = match &mut self.slots[b].ahead {
            Some(a) => finals.into_iter().filter_map(|f| a.push(f)).collect(),
            None => finals,
        };
        self.delay_filtered(b, finals)
    }

    fn delay_filtered(&mut self, b: usize, finals: Vec<Final>) -> Result<Vec<Final>> {
        match &mut self.slots[b].delayed {
            Some(d) => finals
                .into_iter()
                .filter_map(|f| d.push(f).transpose())
                .collect(),
            None => Ok(finals),
        }
    }

    /// Stream `b`'s input has ended: the labels it still owes (a delayed model's last,
    /// partial group, and what its delay filter holds).
    pub(super) async fn finish(&mut self, s: &Session, b: usize) -> Result<Vec<Final>> {
        self.check_session(s)?;
        let (t, g, finished) = (self.slot(b)?.t, self.group, self.slots[b].finished);
        self.slots[b].finished = true;
        let mut out = match !finished && t % g != 0 {
            true => self.finish_group(s, t).await?,
            false => Vec::new(),
        };
        out = self.filtered(b, out)?;
        if let Some(a) = &mut self.slots[b].ahead {
            let rest = a.finish();
            out.extend(self.delay_filtered(b, rest)?);
        }
        if let Some(d) = &mut self.slots[b].delayed {
            out.extend(d.finish());
        }
        Ok(out)
    }

    /// The last, partial group of a delayed model (which streams alone).
    async fn finish_group(&mut self, s: &Session, t: usize) -> Result<Vec<Final>> {
        let g = self.group;
        self.pool.begin();
        self.settle_lstms(false);
        let mut rec = Recorder::new(&s.ctx);
        self.table.clear();
        let (steps, st) = (
            s.step_weights.get().expect("made by Batch::new"),
            &self.state,
        );
        let member = &s.members()[0];
        if let (Some(state), Some(net), Some(w)) = (&st.video, &member.video_tcn, &steps.video) {
            state.encode_rest(&mut rec, &mut self.table, (net, w), t)?;
        }
        for ((arm, state), w) in member.arms.iter().zip(&st.arms).zip(&steps.arms) {
            state
                .tcn
                .encode_rest(&mut rec, &mut self.table, (&arm.1.tcn, &w.tcn), t)?;
        }
        let mut finals = self.finals(s, rec, &[Some((t - t % g, t))]).await?;
        finals.remove(0)
    }

    /// Record the decoder steps of each stream's samples `first..end` (one group at most), the
    /// fusion (the graph and the head are the whole-trial run's own) over every stream's rows, read them back and return each stream's
    /// samples, or for a stream whose outputs are not finite the error naming the sample (the
    /// others' rows touch none of its). Rows of a stream with no span, or of a group cut short by
    /// the end of the input, are computed and read back but not returned.
    async fn finals(
        &mut self,
        s: &Session,
        mut rec: Recorder<'_>,
        spans: &[Option<(usize, usize)>],
    ) -> Result<Vec<Result<Vec<Final>>>> {
        let (ctx, cfg, g) = (&s.ctx, &s.meta.model, self.group);
        let (h, rows) = (cfg.hidden, self.members * self.len() * g);
        let at = |d: usize| -> Vec<Option<(usize, usize)>> {
            (spans.iter())
                .map(|sp| sp.and_then(|(first, end)| (first + d < end).then_some((first + d, d))))
                .collect()
        };
        let (steps, st) = (
            s.step_weights.get().expect("made by Batch::new"),
            &self.state,
        );
        let member = &s.members()[0];
        let mut nodes = Vec::new();
        if let (Some(state), Some(net), Some(w)) = (&st.video, &member.video_tcn, &steps.video) {
            for d in 0..g {
                state.decode(&mut rec, &mut self.table, (net, w), &at(d), g == 1)?;
            }
            nodes.push(state.out.reshaped(&[rows, h])?);
        }
        for ((arm, state), w) in member.arms.iter().zip(&st.arms).zip(&steps.arms) {
            for d in 0..g {
                state.tcn.decode(
                    &mut rec,
                    &mut self.table,
                    (&arm.1.tcn, &w.tcn),
                    &at(d),
                    g == 1,
                )?;
            }
            let out = state.tcn.out.reshaped(&[rows, h])?;
            match &state.lstm {
                Some(beside) => {
                    let y = match &beside.rows {
                        Some(rows) => rows.clone(),
                        None => beside.state.y.clone(),
                    };
                    elementwise::average(&mut rec, &out, &y, &beside.k)?;
                    nodes.push(beside.k.clone());
                }
                None => nodes.push(out),
            }
        }
        // The tail: every member's graph and head on its rows in one dispatch, then the
        // ensemble's head, as in the whole-trial run.
        let feat = crate::model::concat_nodes(&mut rec, &mut self.pool, &nodes)?;
        let (members, c) = (self.members, cfg.num_classes);
        let side = (self.pool).lease(ctx, "stream.logits", &[rows / members, members * c])?;
        graph_step::graph_head_step(&mut rec, &steps.tail, &feat, &side)?;
        let head = s.encode_head_side(&mut rec, &mut self.pool, &side, members)?;
        self.table.upload(ctx)?;
        self.settle_lstms(true);
        let read = [&head.logits, &head.probs, &head.labels];
        let mut back = rec.finish_read_async(&read).await?;
        let labels = back.pop().expect("three read-backs").into_u32()?;
        let probs = back.pop().expect("three read-backs").into_f32()?;
        let logits = back.pop().expect("three read-backs").into_f32()?;
        let stream_rows = |b: usize, first: usize, end: usize| -> Result<Vec<Final>> {
            let mut out = Vec::with_capacity(end - first);
            for (d, sample) in (first..end).enumerate() {
                let row = b * g + d;
                let probs = probs[row * c..(row + 1) * c].to_vec();
                let logits = logits[row * c..(row + 1) * c].to_vec();
                if !logits.iter().chain(&probs).all(|v| v.is_finite()) {
                    let which = match self.len() {
                        1 => String::new(),
                        _ => format!("stream {b}: "),
                    };
                    return Err(Error::file(
                        &s.weights_path,
                        format!(
                            "{which}the model's outputs at sample {sample} are not finite (NaN or \
                             infinity)"
                        ),
                    ));
                }
                out.push(Final {
                    sample,
                    label: labels[row] as usize,
                    logits,
                    probs,
                });
            }
            Ok(out)
        };
        Ok((spans.iter().enumerate())
            .map(|(b, span)| match *span {
                Some((first, end)) => stream_rows(b, first, end),
                None => Ok(Vec::new()),
            })
            .collect())
    }
}
