//! Online recognition: a [`Stream`] takes one sample at a time (the video feature vector or
//! frame and both arms' kinematics at that time) and returns the samples whose labels became
//! final, equal to what [`Session::run`] gives for them. A zero-delay causal model's output at
//! t depends on no later input, so every push returns its own sample's label (one with a
//! look-ahead, `model.future` = L, trained to label sample t - L at t: that sample's). A causal model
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

use crate::error::{Error, Result};
use crate::model::Session;

mod batch;
mod lstm_state;
mod spread;
mod state;

use batch::Batch;
pub use batch::Ticked;
pub(crate) use state::StepWeights;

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
/// (A batch of one: [`Streams`] advances several in one tick.)
pub struct Stream {
    batch: Batch,
}

/// Several streams over one [`Session`], advanced together: a tick pushes the next sample of
/// any of them and costs about one stream's push in dispatches and submits, since each step is
/// one dispatch for every stream that takes it. Each stream has its own state, count, reset
/// and end, so streams join (a reset) and leave (a finish) while others run. A stream gives
/// exactly what it gives alone. Zero-delay models only: a delayed one makes labels final in
/// groups, and its streams run one at a time.
pub struct Streams {
    batch: Batch,
}

impl Session {
    /// A new stream over this session's weights. The model must be causal: a 'same' ED-TCN
    /// sees about 35 s ahead. A zero-delay one returns each sample's label at its push (one
    /// with a look-ahead, `future` pushes later), a delayed one a group's at the group's last sample ([`Stream::decision_delay`]).
    pub fn stream(&self) -> Result<Stream> {
        Ok(Stream {
            batch: Batch::new(self, 1, self.delay().copied())?,
        })
    }

    /// A new stream whose delay filter is the one for a latency budget of `seconds`
    /// (`WeightsMeta::delay_within`), whatever the session's: streams of one model with other
    /// budgets.
    pub fn stream_with_delay(&self, seconds: f64) -> Result<Stream> {
        Ok(Stream {
            batch: Batch::new(self, 1, self.delay_for(seconds)?)?,
        })
    }

    /// `n` streams over this session's weights in one batch ([`Streams`]), labelling through
    /// the session's delay filter; a zero-delay causal model.
    pub fn streams(&self, n: usize) -> Result<Streams> {
        Ok(Streams {
            batch: Batch::new(self, n, self.delay().copied())?,
        })
    }

    /// [`Session::streams`] with the delay filter for a latency budget of `seconds`.
    pub fn streams_with_delay(&self, n: usize, seconds: f64) -> Result<Streams> {
        Ok(Streams {
            batch: Batch::new(self, n, self.delay_for(seconds)?)?,
        })
    }

    fn delay_for(&self, seconds: f64) -> Result<Option<crate::model::DelayFilter>> {
        self.meta
            .delay_within(Some(seconds))
            .map_err(|m| Error::usage(format!("{}: {m}", self.weights_path)))
    }
}

impl Stream {
    /// Samples pushed since the stream began or was last reset.
    pub fn samples(&self) -> usize {
        self.batch.samples(0).expect("stream 0")
    }

    /// The most samples after sample t that its label waits for: the rest of its group at
    /// most (0 at zero delay, 7 with three levels), plus the model's look-ahead
    /// (`model.future`) and the delay filter's.
    pub fn decision_delay(&self) -> usize {
        self.batch.group - 1 + self.batch.future + self.delay_filter().map_or(0, |f| f.lookahead)
    }

    /// The delay filter this stream labels with (none for a filter that changes nothing).
    pub fn delay_filter(&self) -> Option<&crate::model::DelayFilter> {
        self.batch.delay_filter()
    }

    /// Whether [`Stream::finish`] has been called since the stream began or was last reset.
    pub fn is_finished(&self) -> bool {
        self.batch.is_finished(0).expect("stream 0")
    }

    /// Start again at sample 0, as if the stream were new.
    pub fn reset(&mut self) {
        self.batch.reset(0).expect("stream 0")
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
        let mut out = self.batch.tick(s, &[(0, *x)]).await?;
        out.pop().map_or(Ok(Vec::new()), |(_, f)| f)
    }

    /// The input has ended: the labels a delayed model still owes, those of the last group
    /// if the input ended part way through it (none at zero delay), and what the delay filter
    /// holds. The offline model runs each level at its real length, pooling a level's last
    /// output alone where the length is odd; this does the same, so the stream's labels are
    /// [`Session::run`]'s on the samples pushed. Pushes are refused after it until a
    /// [`Stream::reset`]; a second call returns nothing.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn finish(&mut self, s: &Session) -> Result<Vec<Final>> {
        pollster::block_on(self.finish_async(s))
    }

    /// [`Stream::finish`] as a future.
    pub async fn finish_async(&mut self, s: &Session) -> Result<Vec<Final>> {
        self.batch.finish(s, 0).await
    }
}

impl Streams {
    /// Streams in the batch.
    pub fn len(&self) -> usize {
        self.batch.len()
    }

    /// A batch is never empty ([`Session::streams`] refuses 0).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Samples pushed into stream `b` since it began or was last reset.
    pub fn samples(&self, b: usize) -> Result<usize> {
        self.batch.samples(b)
    }

    /// Whether stream `b` has finished since it began or was last reset.
    pub fn is_finished(&self, b: usize) -> Result<bool> {
        self.batch.is_finished(b)
    }

    /// The delay filter the streams label with (none for a filter that changes nothing).
    pub fn delay_filter(&self) -> Option<&crate::model::DelayFilter> {
        self.batch.delay_filter()
    }

    /// The most samples after sample t that its label waits for: the model's look-ahead
    /// (`model.future`) and the delay filter's (and for a delayed model, which streams in a
    /// batch of one, the rest of its group).
    pub fn decision_delay(&self) -> usize {
        self.batch.group - 1 + self.batch.future + self.delay_filter().map_or(0, |f| f.lookahead)
    }

    /// Label every stream through the filter for a latency budget of `seconds` from now on
    /// (each stream's filter starts empty: call it between trials).
    pub fn set_delay(&mut self, s: &Session, seconds: f64) -> Result<()> {
        self.batch.check_session(s)?;
        let f = s.delay_for(seconds)?;
        self.batch.set_delay(f, s.meta.model.num_classes);
        Ok(())
    }

    /// Stream `b` starts again at sample 0 (a new stream joins in its place).
    pub fn reset(&mut self, b: usize) -> Result<()> {
        self.batch.reset(b)
    }

    /// Push the next sample of each stream named (each at most once; the others wait): one
    /// submit and one read-back for all. Returns, for each stream pushed in order, the samples
    /// whose labels became final, or the error that ended that stream alone (its outputs were
    /// not finite: it is finished until a reset) while the others' come as usual. A bad sample
    /// is refused, naming its stream, before any stream advances (the outer error).
    #[cfg(not(target_arch = "wasm32"))]
    pub fn push(&mut self, s: &Session, samples: &[(usize, Sample)]) -> Result<Ticked> {
        pollster::block_on(self.push_async(s, samples))
    }

    /// [`Streams::push`] as a future.
    pub async fn push_async(
        &mut self,
        s: &Session,
        samples: &[(usize, Sample<'_>)],
    ) -> Result<Ticked> {
        self.batch.tick(s, samples).await
    }

    /// Stream `b`'s input has ended: the labels its delay filter still holds. Its pushes are
    /// refused until a reset; the others run on.
    #[cfg(not(target_arch = "wasm32"))]
    pub fn finish(&mut self, s: &Session, b: usize) -> Result<Vec<Final>> {
        pollster::block_on(self.batch.finish(s, b))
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
