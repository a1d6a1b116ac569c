//! A batch of streams' state on the GPU: each convolution's ring of its source, an ED-TCN's
//! steps and levels, the LSTMs' h and c, each with a block per row (a row is one stream of one
//! ensemble member, member-major: row = member * streams + stream), and every member's weights
//! stacked in the layout a step reads. A step takes a place per stream ([`Place`]; none for a
//! stream that does not take it at this tick), which each member's row of it takes, and
//! records one dispatch for all of them.

use crate::error::Result;
use crate::gpu::{Context, Recorder, Tensor};
use crate::kernels::graph_step::StepTail;
use crate::kernels::lstm_step::{self, StepLstm};
use crate::kernels::stream::{self, Place, StepTable, StepWeight};
use crate::model::temporal::{ConvW, Tcn};
use crate::model::Session;

pub(super) use super::lstm_state::LstmState;
use super::spread;

/// One convolution's ring of its source stream, `[rows, slots, stride]`: rows of
/// `stream::padded(cin)`, the padding zeros, never written.
pub(super) struct Ring {
    pub(super) buf: Tensor,
    pub(super) slots: usize,
    pub(super) stride: usize,
}

impl Ring {
    /// Where the source value of index `i` starts in a stream's block.
    pub(super) fn row(&self, i: usize) -> usize {
        (i % self.slots) * self.stride
    }

    /// Where the source value of index `i` of row `r` starts.
    pub(super) fn at(&self, r: usize, i: usize) -> usize {
        r * self.slots * self.stride + self.row(i)
    }
}

/// The places of the streams whose index (`Some(n)`) says they take a step, none if no stream
/// does.
fn places(
    ns: &[Option<usize>],
    place: impl Fn(usize) -> Option<Place>,
) -> Option<Vec<Option<Place>>> {
    let p: Vec<Option<Place>> = ns.iter().map(|n| n.and_then(&place)).collect();
    p.iter().any(Option::is_some).then_some(p)
}

/// One ED-TCN's weights in the layout a step reads, every member's stacked (a copy: the session
/// keeps PyTorch's, which its offline kernels read).
pub(super) struct TcnSteps {
    pub(super) enc: Vec<StepWeight>,
    pub(super) mid: Option<StepLstm>,
    pub(super) dec: Vec<StepWeight>,
}

impl TcnSteps {
    /// The ED-TCN `nets` (one per member, the same shapes) as one stack.
    fn new(rec: &mut Recorder, name: &str, nets: &[&Tcn]) -> Result<TcnSteps> {
        // Level l of each member's `part` (its encoder's or its decoder's convolutions).
        let convs = |rec: &mut Recorder, part: &str, of: fn(&Tcn) -> &[ConvW]| {
            (0..of(nets[0]).len())
                .map(|l| {
                    let each: Vec<_> = (nets.iter())
                        .map(|n| (&of(n)[l].weight, &of(n)[l].bias))
                        .collect();
                    stream::step_weight(rec, &each, &format!("{name}.{part}{l}.step_weight"))
                })
                .collect::<Result<Vec<StepWeight>>>()
        };
        let mid: Option<Vec<_>> = nets.iter().map(|n| n.mid.as_ref()).collect();
        Ok(TcnSteps {
            enc: convs(rec, "enc", |n| &n.enc)?,
            mid: match mid {
                Some(w) => Some(lstm_step::step_lstm(rec, &w, &format!("{name}.mid.step"))?),
                None => None,
            },
            dec: convs(rec, "dec", |n| &n.dec)?,
        })
    }
}

/// An arm's ED-TCN and its LSTM beside it (if any), in step layout.
pub(super) struct ArmSteps {
    pub(super) tcn: TcnSteps,
    pub(super) lstm: Option<StepLstm>,
}

/// The step-layout weights of a session's ED-TCNs and LSTMs (video, then each arm's) and its
/// tail (graph and head), every member's stacked, made on its first stream and shared by every
/// stream after: they are most of a stream's memory.
pub(crate) struct StepWeights {
    pub(super) video: Option<TcnSteps>,
    pub(super) arms: Vec<ArmSteps>,
    pub(super) tail: StepTail,
}

impl StepWeights {
    pub(super) fn new(s: &Session) -> Result<StepWeights> {
        let mut rec = Recorder::new(&s.ctx);
        let members = s.members();
        let videos: Option<Vec<&Tcn>> = members.iter().map(|m| m.video_tcn.as_ref()).collect();
        let video = match videos {
            Some(nets) => Some(TcnSteps::new(&mut rec, "stream.video", &nets)?),
            None => None,
        };
        let arms = (members[0].arms.iter().enumerate())
            .map(|(a, (name, _))| {
                let nets: Vec<&Tcn> = members.iter().map(|m| &m.arms[a].1.tcn).collect();
                let lstms: Option<Vec<_>> =
                    members.iter().map(|m| m.arms[a].1.lstm.as_ref()).collect();
                Ok(ArmSteps {
                    tcn: TcnSteps::new(&mut rec, &format!("stream.{name}.tcn"), &nets)?,
                    lstm: match lstms {
                        Some(w) => Some(lstm_step::step_lstm(
                            &mut rec,
                            &w,
                            &format!("stream.{name}.lstm.step"),
                        )?),
                        None => None,
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let tail = s.step_tail(&mut rec)?;
        rec.submit()?;
        Ok(StepWeights { video, arms, tail })
    }
}

/// The streaming state of one ED-TCN: a ring per convolution, the last two outputs of each
/// encoder level, the bottleneck LSTM's state if it has one, the branch's output.
pub(super) struct TcnState {
    pub(super) enc_rings: Vec<Ring>,
    /// `[rows, 2, width]`: the outputs at even and odd level steps.
    pub(super) enc_pairs: Vec<Tensor>,
    pub(super) mid: Option<LstmState>,
    pub(super) dec_rings: Vec<Ring>,
    /// `[rows, group * hidden]`: the branch's output, a row per sample a tick makes final.
    pub(super) out: Tensor,
}

/// The LSTM beside an arm's ED-TCN, at the full rate.
pub(super) struct BesideLstm {
    pub(super) state: LstmState,
    /// `[group, hidden]`: a delayed model's outputs of the group so far, by `t % group` (none
    /// at zero delay, where the average reads the step's output; a delayed model streams alone).
    pub(super) rows: Option<Tensor>,
    /// `[rows * group, hidden]`: the average of the ED-TCN's output and the LSTM's.
    pub(super) k: Tensor,
}

pub(super) struct ArmState {
    pub(super) tcn: TcnState,
    /// None where the LSTM sits inside the ED-TCN.
    pub(super) lstm: Option<BesideLstm>,
}

pub(super) fn ring(ctx: &Context, name: &str, rows: usize, slots: usize, c: usize) -> Result<Ring> {
    let stride = stream::padded(c);
    Ok(Ring {
        buf: ctx.zeros(name, &[rows, slots, stride])?,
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
        (rows, group): (usize, usize),
    ) -> Result<TcnState> {
        let (mut enc_rings, mut enc_pairs, mut dec_rings) = (Vec::new(), Vec::new(), Vec::new());
        let mut c = cin;
        for (i, conv) in net.enc.iter().enumerate() {
            enc_rings.push(ring(
                ctx,
                &format!("{name}.enc{i}.ring"),
                rows,
                stream::ring_slots(k, 1),
                c,
            )?);
            c = conv.bias.len();
            enc_pairs.push(ctx.zeros(&format!("{name}.enc{i}.pair"), &[rows, 2 * c])?);
        }
        let mid = match &net.mid {
            Some(w) => Some(LstmState::new(
                ctx,
                &format!("{name}.mid"),
                rows,
                c,
                w.hidden,
            )?),
            None => None,
        };
        for (i, conv) in net.dec.iter().enumerate() {
            dec_rings.push(ring(
                ctx,
                &format!("{name}.dec{i}.ring"),
                rows,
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
            out: ctx.zeros(&format!("{name}.out"), &[rows, group * c])?,
        })
    }

    /// Steps a tick of this ED-TCN may take at most (each level's convolution and pooling,
    /// the bottleneck LSTM's, the decoder's for `group` samples, or the end of a group's). At
    /// zero delay a spread level's streams at different phases take up to 3 groups of its
    /// convolution (`spread::most_groups`), two of them due (a step 0 and a later one), each
    /// pooling; at the deepest level a pooling through the bottleneck LSTM takes two entries.
    pub(super) fn steps_per_tick(net: &Tcn, group: usize) -> usize {
        let levels = net.enc.len();
        match group {
            1 => {
                let enc: usize = (0..levels)
                    .map(|l| {
                        let convs = spread::most_groups(1 << l);
                        let per_pool = match (l + 1 == levels, &net.mid) {
                            (true, Some(_)) => 2,
                            _ => 1,
                        };
                        convs + convs.min(2) * per_pool
                    })
                    .sum();
                let dec: usize = (0..levels).map(|l| spread::most_groups(1 << l)).sum();
                enc + dec + 2
            }
            _ => (2 + group) * levels + 2,
        }
    }

    /// Rows `rows` start again (their rings need nothing: a step reads only what was written
    /// since).
    pub(super) fn zero(&self, ctx: &Context, rows: &[usize]) -> Result<()> {
        match &self.mid {
            Some(m) => m.zero(ctx, rows),
            None => Ok(()),
        }
    }

    /// The encoder steps of each stream's sample `ts[b]` (none for a stream not pushed; its
    /// input already in the first ring's slot). Level l's step n reads pooled step n of level
    /// l - 1, so it runs as soon as that is made: a zero-delay model pools (2i - 1, 2i) at the
    /// even step, so level l's step is due when 2^l divides t, its older taps summed at the
    /// pushes before where it is deep (`spread`); a delayed one pools (2i, 2i + 1) at the odd step, so level l
    /// runs whole when 2^l divides t + 1. The deepest level's pooled step goes through the
    /// bottleneck LSTM, if any, into the decoder's first ring. A step is recorded once for the
    /// streams that take the same taps of it, and not at all where none does.
    pub(super) fn encode(
        &self,
        rec: &mut Recorder,
        table: &mut StepTable,
        (net, w): (&Tcn, &TcnSteps),
        ts: &[Option<usize>],
        delayed: bool,
    ) -> Result<()> {
        for (l, (conv, w_step)) in net.enc.iter().zip(&w.enc).enumerate() {
            let (c, k) = (conv.bias.len(), w_step.taps());
            let groups = match delayed {
                true => {
                    let ns = (ts.iter())
                        .map(|t| t.filter(|&t| (t + 1) % (1 << l) == 0).map(|t| t >> l))
                        .collect();
                    vec![(0..k, true, ns)]
                }
                false => {
                    let at = spread::share_push(1 << l, spread::Side::Encoder);
                    spread::groups(ts, 1 << l, k, at)
                }
            };
            for (taps, due, ns) in groups {
                let Some(steps) = places(&ns, |n| Some(Place::conv(n, (n % 2) * c))) else {
                    continue;
                };
                self.enc_step(rec, table, w_step, l, (taps, due), &steps)?;
                if !due {
                    continue;
                }
                let pooled = places(&ns, |n| {
                    match (delayed, n % 2) {
                        // Pooled step i = max(y[2i - 1], y[2i]) (y[0] alone at i = 0).
                        (false, 0) => Some((if n == 0 { 0 } else { c }, 0, n / 2)),
                        // Pooled step i = max(y[2i], y[2i + 1]).
                        (true, 1) => Some((0, c, n / 2)),
                        _ => None,
                    }
                    .map(|(a, b, i)| Place::pool(a, b, i))
                });
                if let Some(p) = pooled {
                    self.pooled(rec, table, (net, w), l, &p)?;
                }
            }
        }
        Ok(())
    }

    /// The taps `taps` of encoder level `l`'s step at each stream's place, into its pair's row
    /// `n % 2`, normalised after where `due`.
    pub(super) fn enc_step(
        &self,
        rec: &mut Recorder,
        table: &mut StepTable,
        w: &StepWeight,
        l: usize,
        taps: (std::ops::Range<usize>, bool),
        steps: &[Option<Place>],
    ) -> Result<()> {
        let (ring, pair) = (&self.enc_rings[l].buf, &self.enc_pairs[l]);
        stream::conv_step_taps(rec, table, ring, 1, w, taps, pair, steps)
    }

    /// Pooled steps of encoder level `l`, for each stream the max of its pair's rows at
    /// offsets `a` and `b` (its place's `newest` and `b`), into the next level's ring at pooled
    /// index `out` (the place's, an index, not an offset), or at the deepest level through the
    /// bottleneck LSTM (if any) into the decoder's first ring.
    pub(super) fn pooled(
        &self,
        rec: &mut Recorder,
        table: &mut StepTable,
        (net, w): (&Tcn, &TcnSteps),
        l: usize,
        at: &[Option<Place>],
    ) -> Result<()> {
        let (pair, c) = (&self.enc_pairs[l], net.enc[l].bias.len());
        let target = match self.enc_rings.get(l + 1) {
            Some(r) => r,
            None => &self.dec_rings[0],
        };
        let into = |p: &Place| Place::pool(p.newest, p.b, target.row(p.out));
        match (&self.mid, &w.mid, l + 1 == net.enc.len()) {
            (Some(state), Some(lstm_w), true) => {
                let x: Vec<_> = at
                    .iter()
                    .map(|p| p.map(|p| Place::pool(p.newest, p.b, 0)))
                    .collect();
                stream::pool_step(rec, table, pair, c, &state.x, &x)?;
                let site = table.last_step();
                state.step(rec, table, site, lstm_w)?;
                // The new h of each stream that stepped, into its place in the ring.
                let y: Vec<_> = at
                    .iter()
                    .map(|p| p.map(|p| Place::pool(0, 0, target.row(p.out))))
                    .collect();
                stream::pool_step(rec, table, &state.y, lstm_w.hidden, &target.buf, &y)
            }
            _ => {
                let p: Vec<_> = at.iter().map(|p| p.as_ref().map(into)).collect();
                stream::pool_step(rec, table, pair, c, &target.buf, &p)
            }
        }
    }

    /// The decoder steps each stream's sample needs (`rows[b]`: the sample and its row in the
    /// tick's output), once its bottleneck step is in the decoder's first ring: level m's step
    /// is due when 2^(levels - 1 - m) divides t, and with `spread` (zero delay) a deep level's
    /// older taps are summed at a push before (`spread`), into the next ring's slot for it
    /// (whose value before, the next level's window has left by then); the last level writes
    /// the sample's row of the branch's output.
    pub(super) fn decode(
        &self,
        rec: &mut Recorder,
        table: &mut StepTable,
        (net, w): (&Tcn, &TcnSteps),
        rows: &[Option<(usize, usize)>],
        spread: bool,
    ) -> Result<()> {
        let levels = net.enc.len();
        let ts: Vec<Option<usize>> = rows.iter().map(|a| a.map(|(t, _)| t)).collect();
        for (m, (conv, w_step)) in net.dec.iter().zip(&w.dec).enumerate() {
            let (period, c, k) = (1 << (levels - 1 - m), conv.bias.len(), w_step.taps());
            // Not spread, a share never comes: each step whole at its due push.
            let at = spread
                .then(|| spread::share_push(period, spread::Side::Decoder))
                .flatten();
            let ring = &self.dec_rings[m].buf;
            let out = match self.dec_rings.get(m + 1) {
                Some(next) => &next.buf,
                None => &self.out,
            };
            for (taps, due, ns) in spread::groups(&ts, period, k, at) {
                let steps: Vec<Option<Place>> = (ns.iter().zip(rows))
                    .map(|(n, a)| {
                        let (j, (_, row)) = (n.as_ref()?, a.as_ref()?);
                        Some(match self.dec_rings.get(m + 1) {
                            Some(next) => Place::conv(*j, next.row(*j)),
                            None => Place::conv(*j, row * c),
                        })
                    })
                    .collect();
                stream::conv_step_taps(rec, table, ring, 2, w_step, (taps, due), out, &steps)?;
            }
        }
        Ok(())
    }

    /// The steps a delayed model still owes when its input ends after `t` samples, part way
    /// through a group: at each level, the step whose input the last pooled step of the level
    /// before made, and the level's last pooled step, over one output where its length is odd
    /// (the offline model's ceil-mode pooling, `Tcn::encode`). A delayed model streams alone:
    /// stream 0 of a batch of one.
    pub(super) fn encode_rest(
        &self,
        rec: &mut Recorder,
        table: &mut StepTable,
        (net, w): (&Tcn, &TcnSteps),
        t: usize,
    ) -> Result<()> {
        for (l, (conv, w_step)) in net.enc.iter().zip(&w.enc).enumerate() {
            // Steps the pushes ran at this level, and the level's real length.
            let (ran, len) = (t >> l, t.div_ceil(1 << l));
            let c = conv.bias.len();
            if ran < len {
                let p = [Some(Place::conv(ran, (ran % 2) * c))];
                self.enc_step(rec, table, w_step, l, (0..w_step.taps(), true), &p)?;
            }
            // Pooled steps the pushes made (at odd steps), and the ones the next level reads.
            if ran / 2 < len.div_ceil(2) {
                let i = len.div_ceil(2) - 1;
                let b = if 2 * i + 1 < len { c } else { 0 };
                self.pooled(rec, table, (net, w), l, &[Some(Place::pool(0, b, i))])?;
            }
        }
        Ok(())
    }

    /// Write sample `t`'s input into the first ring at each of `rows` (a stream's row of
    /// each member).
    pub(super) fn input(&self, ctx: &Context, rows: &[usize], t: usize, x: &[f32]) -> Result<()> {
        let r = &self.enc_rings[0];
        for &row in rows {
            ctx.write_at(&r.buf, r.at(row, t), x)?;
        }
        Ok(())
    }
}

/// A batch's state: its video ED-TCN's and each arm's, with a row per member and stream.
pub(super) struct BatchState {
    pub(super) video: Option<TcnState>,
    pub(super) arms: Vec<ArmState>,
}

impl BatchState {
    /// The state of `s`'s members for `streams` streams labelled `group` at a time, and the
    /// steps a tick records at most (each for every row).
    pub(super) fn new(s: &Session, streams: usize, group: usize) -> Result<(BatchState, usize)> {
        let (ctx, cfg, member) = (&s.ctx, &s.meta.model, &s.members()[0]);
        let rows = streams * s.members().len();
        let at = (rows, group);
        let mut steps = 0;
        let video = match &member.video_tcn {
            Some(net) => {
                steps += TcnState::steps_per_tick(net, group);
                let n = cfg.feature_dim;
                Some(TcnState::new(ctx, "stream.video", net, n, cfg.kernel, at)?)
            }
            None => None,
        };
        let mut arms = Vec::new();
        for (name, arm) in &member.arms {
            let n = |s: &str| format!("stream.{name}.{s}");
            steps += TcnState::steps_per_tick(&arm.tcn, group) + 1;
            let lstm = match &arm.lstm {
                Some(w) => Some(BesideLstm {
                    state: LstmState::new(ctx, &n("lstm"), rows, arm.input, w.hidden)?,
                    rows: match group {
                        1 => None,
                        _ => Some(ctx.zeros(&n("lstm.rows"), &[group, w.hidden])?),
                    },
                    k: ctx.zeros(&n("k"), &[rows * group, cfg.hidden])?,
                }),
                None => None,
            };
            arms.push(ArmState {
                tcn: TcnState::new(ctx, &n("tcn"), &arm.tcn, arm.input, cfg.kernel, at)?,
                lstm,
            });
        }
        Ok((BatchState { video, arms }, steps))
    }
}
