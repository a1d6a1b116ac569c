//! A stream's state on the GPU: each convolution's ring of its source, an ED-TCN's steps
//! and levels, the LSTMs' h and c, and the weights in the layout a step reads.

use crate::error::Result;
use crate::gpu::{Context, Recorder, Tensor};
use crate::kernels::lstm::{self, LstmWeights};
use crate::kernels::stream::{self, RingWindow, StepWeight};
use crate::model::temporal::{ConvW, Tcn};
use crate::model::Session;

/// One convolution's ring of its source stream, `[slots, stride]`: rows of `stream::padded(cin)`,
/// the padding zeros, never written.
pub(super) struct Ring {
    pub(super) buf: Tensor,
    pub(super) slots: usize,
    pub(super) stride: usize,
}

impl Ring {
    /// Where the source value of index `i` starts.
    pub(super) fn row(&self, i: usize) -> usize {
        (i % self.slots) * self.stride
    }
}

/// One ED-TCN's convolution weights in the layout a step reads (a copy: the session keeps
/// PyTorch's, which its offline kernels read).
pub(super) struct TcnSteps {
    pub(super) enc: Vec<StepWeight>,
    pub(super) dec: Vec<StepWeight>,
}

impl TcnSteps {
    pub(super) fn new(rec: &mut Recorder, name: &str, net: &Tcn) -> Result<TcnSteps> {
        let mut steps = |part: &str, convs: &[ConvW]| -> Result<Vec<StepWeight>> {
            (convs.iter().enumerate())
                .map(|(i, c)| {
                    stream::step_weight(rec, &c.weight, &format!("{name}.{part}{i}.step_weight"))
                })
                .collect()
        };
        Ok(TcnSteps {
            enc: steps("enc", &net.enc)?,
            dec: steps("dec", &net.dec)?,
        })
    }
}

/// The step-layout weights of a session's ED-TCNs (video, then each arm's), made on its first
/// stream and shared by every stream after: they are most of a stream's memory.
pub(crate) struct StepWeights {
    pub(super) video: Option<TcnSteps>,
    pub(super) arms: Vec<TcnSteps>,
}

impl StepWeights {
    pub(super) fn new(s: &Session) -> Result<StepWeights> {
        let mut rec = Recorder::new(&s.ctx);
        let video = match &s.only().video_tcn {
            Some(net) => Some(TcnSteps::new(&mut rec, "stream.video", net)?),
            None => None,
        };
        let arms = (s.only().arms.iter())
            .map(|(name, arm)| TcnSteps::new(&mut rec, &format!("stream.{name}.tcn"), &arm.tcn))
            .collect::<Result<Vec<_>>>()?;
        rec.submit()?;
        Ok(StepWeights { video, arms })
    }
}

/// One LSTM's streaming state: its input at this step, h and c twice (a step reads one copy and
/// writes the other), its gates and output.
pub(super) struct LstmState {
    /// `[1, 1, I]`
    pub(super) x: Tensor,
    pub(super) h: [Tensor; 2],
    pub(super) c: [Tensor; 2],
    pub(super) gates: Tensor,
    /// `[1, 1, H]`
    pub(super) y: Tensor,
}

impl LstmState {
    pub(super) fn new(ctx: &Context, name: &str, input: usize, hidden: usize) -> Result<LstmState> {
        let z = |s: &str, shape: &[usize]| ctx.zeros(&format!("{name}.{s}"), shape);
        Ok(LstmState {
            x: z("x", &[1, 1, input])?,
            h: [z("h0", &[1, hidden])?, z("h1", &[1, hidden])?],
            c: [z("c0", &[1, hidden])?, z("c1", &[1, hidden])?],
            gates: z("gates", &[1, 1, 4 * hidden])?,
            y: z("y", &[1, 1, hidden])?,
        })
    }

    /// Step `n` from the state step n - 1 left (zeros at step 0).
    pub(super) fn step(&self, rec: &mut Recorder, w: &LstmWeights, n: usize) -> Result<()> {
        let (read, write) = (n % 2, (n + 1) % 2);
        let init = (n > 0).then(|| (&self.h[read], &self.c[read]));
        lstm::lstm(
            rec,
            w,
            &self.x,
            init,
            &self.gates,
            &self.y,
            &self.h[write],
            &self.c[write],
        )
    }
}

/// The streaming state of one ED-TCN: a ring per convolution, the last two outputs of each
/// encoder level, the bottleneck LSTM's state if it has one, the branch's output.
pub(super) struct TcnState {
    pub(super) enc_rings: Vec<Ring>,
    /// `[2, width]`: the outputs at even and odd level steps.
    pub(super) enc_pairs: Vec<Tensor>,
    pub(super) mid: Option<LstmState>,
    pub(super) dec_rings: Vec<Ring>,
    /// `[group, hidden]`: the branch's output, a row per sample a push makes final.
    pub(super) out: Tensor,
}

/// The LSTM beside an arm's ED-TCN, at the full rate.
pub(super) struct BesideLstm {
    pub(super) state: LstmState,
    /// `[group, hidden]`: a delayed model's outputs of the group so far, by `t % group` (none
    /// at zero delay, where the average reads the step's output).
    pub(super) rows: Option<Tensor>,
    /// `[group, hidden]`: the average of the ED-TCN's output and the LSTM's.
    pub(super) k: Tensor,
}

pub(super) struct ArmState {
    pub(super) tcn: TcnState,
    /// None where the LSTM sits inside the ED-TCN.
    pub(super) lstm: Option<BesideLstm>,
}

pub(super) fn ring(ctx: &Context, name: &str, slots: usize, c: usize) -> Result<Ring> {
    let stride = stream::padded(c);
    Ok(Ring {
        buf: ctx.zeros(name, &[slots, stride])?,
        slots,
        stride,
    })
}

impl TcnState {
    pub(super) fn new(
        ctx: &Context,
        name: &str,
        net: &Tcn,
        cin: usize,
        k: usize,
        group: usize,
    ) -> Result<TcnState> {
        let (mut enc_rings, mut enc_pairs, mut dec_rings) = (Vec::new(), Vec::new(), Vec::new());
        let mut c = cin;
        for (i, conv) in net.enc.iter().enumerate() {
            enc_rings.push(ring(
                ctx,
                &format!("{name}.enc{i}.ring"),
                stream::ring_slots(k, 1),
                c,
            )?);
            c = conv.bias.len();
            enc_pairs.push(ctx.zeros(&format!("{name}.enc{i}.pair"), &[2, c])?);
        }
        let mid = match &net.mid {
            Some(w) => Some(LstmState::new(ctx, &format!("{name}.mid"), c, w.hidden)?),
            None => None,
        };
        for (i, conv) in net.dec.iter().enumerate() {
            dec_rings.push(ring(
                ctx,
                &format!("{name}.dec{i}.ring"),
                stream::ring_slots(k, 2),
                c,
            )?);
            c = conv.bias.len();
        }
        Ok(TcnState {
            enc_rings,
            enc_pairs,
            mid,
            dec_rings,
            out: ctx.zeros(&format!("{name}.out"), &[group, c])?,
        })
    }

    /// The encoder steps of sample `t` (its input already in the first ring's slot). Level l's
    /// step n reads pooled step n of level l - 1, so it runs as soon as that is made: a
    /// zero-delay model pools (2i - 1, 2i) at the even step, so level l runs when 2^l divides
    /// t; a delayed one pools (2i, 2i + 1) at the odd step, so level l runs when 2^l divides
    /// t + 1. The deepest level's pooled step goes through the bottleneck LSTM, if any, into
    /// the decoder's first ring.
    pub(super) fn encode(
        &self,
        rec: &mut Recorder,
        net: &Tcn,
        w: &TcnSteps,
        t: usize,
        delayed: bool,
    ) -> Result<()> {
        for (l, (conv, w_step)) in net.enc.iter().zip(&w.enc).enumerate() {
            let phase = if delayed { t + 1 } else { t };
            if phase % (1 << l) != 0 {
                break;
            }
            let n = t >> l;
            let c = conv.bias.len();
            self.enc_step(rec, conv, w_step, l, n)?;
            match (delayed, n % 2) {
                // Pooled step i = max(y[2i - 1], y[2i]) (y[0] alone at i = 0).
                (false, 0) => self.pooled(rec, net, l, if n == 0 { 0 } else { c }, 0, n / 2)?,
                // Pooled step i = max(y[2i], y[2i + 1]).
                (true, 1) => self.pooled(rec, net, l, 0, c, n / 2)?,
                _ => {}
            }
        }
        Ok(())
    }

    /// Step `n` of encoder level `l`, into its pair's row `n % 2`.
    pub(super) fn enc_step(
        &self,
        rec: &mut Recorder,
        conv: &ConvW,
        w: &StepWeight,
        l: usize,
        n: usize,
    ) -> Result<()> {
        let window = RingWindow { newest: n, up: 1 };
        let (ring, pair) = (&self.enc_rings[l].buf, &self.enc_pairs[l]);
        let at = (n % 2) * conv.bias.len();
        stream::conv_step(rec, ring, window, w, &conv.bias, true, pair, at)
    }

    /// Pooled step `i` of encoder level `l`, the max of its pair's rows at offsets `a` and `b`,
    /// into the next level's ring, or at the deepest level through the bottleneck LSTM (if
    /// any) into the decoder's first ring.
    pub(super) fn pooled(
        &self,
        rec: &mut Recorder,
        net: &Tcn,
        l: usize,
        a: usize,
        b: usize,
        i: usize,
    ) -> Result<()> {
        let (pair, c) = (&self.enc_pairs[l], net.enc[l].bias.len());
        let target = match self.enc_rings.get(l + 1) {
            Some(r) => r,
            None => &self.dec_rings[0],
        };
        match (&self.mid, &net.mid, l + 1 == net.enc.len()) {
            (Some(state), Some(lstm_w), true) => {
                stream::pool_step(rec, pair, a, b, c, &state.x, 0)?;
                state.step(rec, lstm_w, i)?;
                rec.copy_into(&state.y, &target.buf, target.row(i))
            }
            _ => stream::pool_step(rec, pair, a, b, c, &target.buf, target.row(i)),
        }
    }

    /// The decoder steps sample `t`'s output needs, once its bottleneck step is in the
    /// decoder's first ring: level m runs when 2^(levels - 1 - m) divides t; the last writes
    /// row `row` of the branch's output.
    pub(super) fn decode(
        &self,
        rec: &mut Recorder,
        net: &Tcn,
        w: &TcnSteps,
        t: usize,
        row: usize,
    ) -> Result<()> {
        let levels = net.enc.len();
        for (m, (conv, w_step)) in net.dec.iter().zip(&w.dec).enumerate() {
            let shift = levels - 1 - m;
            if !t.is_multiple_of(1 << shift) {
                continue;
            }
            let j = t >> shift;
            let window = RingWindow { newest: j, up: 2 };
            let ring = &self.dec_rings[m].buf;
            let (out, at) = match self.dec_rings.get(m + 1) {
                Some(next) => (&next.buf, next.row(j)),
                None => (&self.out, row * conv.bias.len()),
            };
            stream::conv_step(rec, ring, window, w_step, &conv.bias, true, out, at)?;
        }
        Ok(())
    }

    /// The steps a delayed model still owes when its input ends after `t` samples, part way
    /// through a group: at each level, the step whose input the last pooled step of the level
    /// before made, and the level's last pooled step, over one output where its length is odd
    /// (the offline model's ceil-mode pooling, `Tcn::encode`).
    pub(super) fn encode_rest(
        &self,
        rec: &mut Recorder,
        net: &Tcn,
        w: &TcnSteps,
        t: usize,
    ) -> Result<()> {
        for (l, (conv, w_step)) in net.enc.iter().zip(&w.enc).enumerate() {
            // Steps the pushes ran at this level, and the level's real length.
            let (ran, len) = (t >> l, t.div_ceil(1 << l));
            let c = conv.bias.len();
            if ran < len {
                self.enc_step(rec, conv, w_step, l, ran)?;
            }
            // Pooled steps the pushes made (at odd steps), and the ones the next level reads.
            if ran / 2 < len.div_ceil(2) {
                let i = len.div_ceil(2) - 1;
                let b = if 2 * i + 1 < len { c } else { 0 };
                self.pooled(rec, net, l, 0, b, i)?;
            }
        }
        Ok(())
    }

    /// Write sample `t`'s input into the first ring.
    pub(super) fn input(&self, ctx: &Context, t: usize, x: &[f32]) -> Result<()> {
        let r = &self.enc_rings[0];
        ctx.write_at(&r.buf, r.row(t), x)
    }
}
