//! The temporal branches: Lea's ED-TCN (video and each arm) and each arm's LSTM, averaged with
//! its ED-TCN, or (`arm_lstm: bottleneck`) inside it, between encoder and decoder.

use crate::config::{ArmLstm, ModelConfig};
use crate::error::Result;
use crate::gpu::{BufferPool, Recorder, Tensor};
use crate::kernels::conv::{self, TemporalPadding};
use crate::kernels::lstm::{self, LstmWeights};
use crate::kernels::{elementwise, layout, tcn};
use crate::model::load::TensorLoader;

pub(crate) struct ConvW {
    pub weight: Tensor,
    pub bias: Tensor,
}

/// One ED-TCN: encoder levels (conv, channel norm, pool by 2), an LSTM over the pooled
/// sequence if it has one (as wide as the encoder's output), then decoder levels (upsample by
/// 2, conv, channel norm).
pub(crate) struct Tcn {
    pub enc: Vec<ConvW>,
    pub mid: Option<LstmWeights>,
    pub dec: Vec<ConvW>,
}

/// One arm (or both arms together, `tcn_kv_nosplit`): an ED-TCN and, beside it on the same
/// input, an LSTM (none where the LSTM sits in the ED-TCN).
pub(crate) struct Arm {
    pub tcn: Tcn,
    pub lstm: Option<LstmWeights>,
    /// Inputs per sample.
    pub input: usize,
}

/// PyTorch's `{prefix}.weight_ih_l0`, ... of a one-layer LSTM.
fn load_lstm(l: &TensorLoader, prefix: &str, cin: usize, hidden: usize) -> Result<LstmWeights> {
    let g = 4 * hidden;
    let t = |n: &str, shape: &[usize]| l.take(&format!("{prefix}.{n}"), shape).map(|t| t.data);
    LstmWeights::upload(
        l.ctx,
        prefix,
        cin,
        hidden,
        &t("weight_ih_l0", &[g, cin])?,
        &t("weight_hh_l0", &[g, hidden])?,
        &t("bias_ih_l0", &[g])?,
        &t("bias_hh_l0", &[g])?,
    )
}

/// A one-layer LSTM over a whole sequence `x [T, 1, I]` from zeros; returns `y [T, 1, H]`.
fn sequence_lstm(
    rec: &mut Recorder,
    pool: &mut BufferPool,
    name: &str,
    w: &LstmWeights,
    x: &Tensor,
) -> Result<Tensor> {
    let ctx = rec.ctx();
    let (t, h) = (x.dims::<3>("lstm")?[0], w.hidden);
    let gates = pool.lease(ctx, &format!("{name}.gates"), &[t, 1, 4 * h])?;
    let y = pool.lease(ctx, &format!("{name}.y"), &[t, 1, h])?;
    let hn = pool.lease(ctx, &format!("{name}.h_n"), &[1, h])?;
    let cn = pool.lease(ctx, &format!("{name}.c_n"), &[1, h])?;
    lstm::lstm(rec, w, x, &gates, &y, &hn, &cn)?;
    Ok(y)
}

impl Tcn {
    /// `{prefix}.{enc,dec}.{i}.{weight,bias}` (and `{prefix}.mid_lstm.*` with `mid_lstm`) for
    /// an input of `cin` channels.
    pub fn load(
        l: &TensorLoader,
        prefix: &str,
        cin: usize,
        cfg: &ModelConfig,
        mid_lstm: bool,
    ) -> Result<Tcn> {
        let mut c = cin;
        let mut levels = |part: &str, widths: &[usize]| -> Result<Vec<ConvW>> {
            let mut out = Vec::new();
            for (i, &w) in widths.iter().enumerate() {
                let name = format!("{prefix}.{part}.{i}");
                out.push(ConvW {
                    weight: l.upload(&format!("{name}.weight"), &[w, c, cfg.kernel])?,
                    bias: l.upload(&format!("{name}.bias"), &[w])?,
                });
                c = w;
            }
            Ok(out)
        };
        let enc = levels("enc", &cfg.encoder)?;
        let dec = levels("dec", &cfg.decoder)?;
        let width = *cfg.encoder.last().expect("the config has levels");
        let mid = match mid_lstm {
            true => Some(load_lstm(l, &format!("{prefix}.mid_lstm"), width, width)?),
            false => None,
        };
        Ok(Tcn { enc, mid, dec })
    }

    /// The ED-TCN on a time-major `[T, C]` input; returns time-major `[T, hidden]`.
    pub fn encode_time_major(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        x_tc: &Tensor,
        cfg: &ModelConfig,
    ) -> Result<Tensor> {
        let ctx = rec.ctx();
        let [t, c] = x_tc.dims::<2>("ed-tcn")?;
        let x_ct = pool.lease(ctx, &format!("{name}.in_ct"), &[1, c, t])?;
        layout::transpose(rec, &x_tc.reshaped(&[1, t, c])?, &x_ct)?;
        let y = self.encode(rec, pool, name, &x_ct, cfg)?;
        let out = pool.lease(ctx, &format!("{name}.out_tc"), &[1, t, cfg.hidden])?;
        layout::transpose(rec, &y, &out)?;
        out.reshaped(&[t, cfg.hidden])
    }

    /// The ED-TCN on `[1, C, T]`. Each level runs at its real length (T, ceil(T/2), ...),
    /// which equals the training tool's pad-to-a-multiple-of-8 with masking (docs/model.md).
    fn encode(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        x: &Tensor,
        cfg: &ModelConfig,
    ) -> Result<Tensor> {
        let ctx = rec.ctx();
        let padding = if cfg.causal {
            TemporalPadding::Causal
        } else {
            TemporalPadding::Same
        };
        // A zero-delay model pools steps (2i - 1, 2i), so no output waits for a later input.
        let shift = usize::from(cfg.zero_delay);
        let mut lens = vec![x.dims::<3>("ed-tcn")?[2]];
        for _ in &self.enc {
            lens.push(lens.last().unwrap().div_ceil(2));
        }
        let mut h = x.clone();
        for (i, c) in self.enc.iter().enumerate() {
            let w = c.bias.len();
            let y = pool.lease(ctx, &format!("{name}.enc{i}.conv"), &[1, w, lens[i]])?;
            conv::conv1d(rec, padding, &h, &c.weight, Some(&c.bias), false, &y)?;
            let n = pool.lease(ctx, &format!("{name}.enc{i}.norm"), &[1, w, lens[i]])?;
            tcn::channel_norm(rec, &y, &n)?;
            let p = pool.lease(ctx, &format!("{name}.enc{i}.pool"), &[1, w, lens[i + 1]])?;
            tcn::max_pool_time(rec, &n, 2, shift, &p)?;
            h = p;
        }
        let levels = self.enc.len();
        if let Some(w) = &self.mid {
            h = self.encode_mid(rec, pool, name, w, &h)?;
        }
        for (i, c) in self.dec.iter().enumerate() {
            let len = lens[levels - 1 - i];
            let cin = h.shape()[1];
            let up = pool.lease(ctx, &format!("{name}.dec{i}.up"), &[1, cin, len])?;
            tcn::upsample_time(rec, &h, 2, &up)?;
            let w = c.bias.len();
            let y = pool.lease(ctx, &format!("{name}.dec{i}.conv"), &[1, w, len])?;
            conv::conv1d(rec, padding, &up, &c.weight, Some(&c.bias), false, &y)?;
            let n = pool.lease(ctx, &format!("{name}.dec{i}.norm"), &[1, w, len])?;
            tcn::channel_norm(rec, &y, &n)?;
            h = n;
        }
        Ok(h)
    }

    /// The bottleneck LSTM over the pooled `[1, C, L]`; returns `[1, C, L]`. It runs at the
    /// real pooled length, as the training tool's LSTM does before its padded steps.
    fn encode_mid(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        w: &LstmWeights,
        h: &Tensor,
    ) -> Result<Tensor> {
        let ctx = rec.ctx();
        let [_, c, len] = h.dims::<3>("bottleneck lstm")?;
        let x = pool.lease(ctx, &format!("{name}.mid.x"), &[1, len, c])?;
        layout::transpose(rec, h, &x)?;
        let y = sequence_lstm(
            rec,
            pool,
            &format!("{name}.mid"),
            w,
            &x.reshaped(&[len, 1, c])?,
        )?;
        let out = pool.lease(ctx, &format!("{name}.mid.out"), &[1, c, len])?;
        layout::transpose(rec, &y.reshaped(&[1, len, c])?, &out)?;
        Ok(out)
    }
}

impl Arm {
    /// `{prefix}.tcn.*` and `{prefix}.lstm.*` (PyTorch's `weight_ih_l0`, ...; in the ED-TCN,
    /// `{prefix}.tcn.mid_lstm.*`) for `cin` inputs.
    pub fn load(l: &TensorLoader, prefix: &str, cin: usize, cfg: &ModelConfig) -> Result<Arm> {
        let inside = cfg.arm_lstm == ArmLstm::Bottleneck;
        let lstm = match inside {
            true => None,
            false => Some(load_lstm(l, &format!("{prefix}.lstm"), cin, cfg.hidden)?),
        };
        Ok(Arm {
            tcn: Tcn::load(l, &format!("{prefix}.tcn"), cin, cfg, inside)?,
            lstm,
            input: cin,
        })
    }

    /// ED-TCN and LSTM on `[T, C]`, averaged (or the ED-TCN alone, its LSTM inside) ->
    /// `[T, hidden]`.
    pub fn encode(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        name: &str,
        x_tc: &Tensor,
        cfg: &ModelConfig,
    ) -> Result<Tensor> {
        let ctx = rec.ctx();
        let [t, c] = x_tc.dims::<2>("arm")?;
        let h = cfg.hidden;
        let tcn_out = self.tcn.encode_time_major(rec, pool, name, x_tc, cfg)?;
        let Some(w) = &self.lstm else {
            return Ok(tcn_out);
        };
        let y = sequence_lstm(
            rec,
            pool,
            &format!("{name}.lstm"),
            w,
            &x_tc.reshaped(&[t, 1, c])?,
        )?;
        let k = pool.lease(ctx, &format!("{name}.k"), &[t, h])?;
        elementwise::average(rec, &tcn_out, &y, &k)?;
        Ok(k)
    }
}
