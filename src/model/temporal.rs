//! The temporal branches: Lea's ED-TCN (video and each arm) and each arm's LSTM, averaged with
//! its ED-TCN.

use crate::config::ModelConfig;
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

/// One ED-TCN: encoder levels (conv, channel norm, pool by 2), then decoder levels (upsample by
/// 2, conv, channel norm).
pub(crate) struct Tcn {
    pub enc: Vec<ConvW>,
    pub dec: Vec<ConvW>,
}

/// One arm (or both arms together, `tcn_kv_nosplit`): an ED-TCN and an LSTM on the same input.
pub(crate) struct Arm {
    pub tcn: Tcn,
    pub lstm: LstmWeights,
}

impl Tcn {
    /// `{prefix}.{enc,dec}.{i}.{weight,bias}` for an input of `cin` channels.
    pub fn load(l: &TensorLoader, prefix: &str, cin: usize, cfg: &ModelConfig) -> Result<Tcn> {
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
        Ok(Tcn { enc, dec })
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
        let x_ct = pool.get(ctx, &format!("{name}.in_ct"), &[1, c, t])?;
        layout::transpose(rec, &x_tc.reshaped(&[1, t, c])?, &x_ct)?;
        let y = self.encode(rec, pool, name, &x_ct, cfg)?;
        let out = pool.get(ctx, &format!("{name}.out_tc"), &[1, t, cfg.hidden])?;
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
            let y = pool.get(ctx, &format!("{name}.enc{i}.conv"), &[1, w, lens[i]])?;
            conv::conv1d(rec, padding, &h, &c.weight, Some(&c.bias), false, &y)?;
            let n = pool.get(ctx, &format!("{name}.enc{i}.norm"), &[1, w, lens[i]])?;
            tcn::channel_norm(rec, &y, &n)?;
            let p = pool.get(ctx, &format!("{name}.enc{i}.pool"), &[1, w, lens[i + 1]])?;
            tcn::max_pool_time(rec, &n, 2, shift, &p)?;
            h = p;
        }
        let levels = self.enc.len();
        for (i, c) in self.dec.iter().enumerate() {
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
}

impl Arm {
    /// `{prefix}.tcn.*` and `{prefix}.lstm.*` (PyTorch's `weight_ih_l0`, ...) for `cin` inputs.
    pub fn load(l: &TensorLoader, prefix: &str, cin: usize, cfg: &ModelConfig) -> Result<Arm> {
        let g = 4 * cfg.hidden;
        let t =
            |n: &str, shape: &[usize]| l.take(&format!("{prefix}.lstm.{n}"), shape).map(|t| t.data);
        let lstm = LstmWeights::upload(
            l.ctx,
            &format!("{prefix}.lstm"),
            cin,
            cfg.hidden,
            &t("weight_ih_l0", &[g, cin])?,
            &t("weight_hh_l0", &[g, cfg.hidden])?,
            &t("bias_ih_l0", &[g])?,
            &t("bias_hh_l0", &[g])?,
        )?;
        Ok(Arm {
            tcn: Tcn::load(l, &format!("{prefix}.tcn"), cin, cfg)?,
            lstm,
        })
    }

    /// ED-TCN and LSTM on `[T, C]`, averaged -> `[T, hidden]`.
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
        let gates = pool.get(ctx, &format!("{name}.lstm.gates"), &[t, 1, 4 * h])?;
        let y = pool.get(ctx, &format!("{name}.lstm.y"), &[t, 1, h])?;
        let hn = pool.get(ctx, &format!("{name}.lstm.h_n"), &[1, h])?;
        let cn = pool.get(ctx, &format!("{name}.lstm.c_n"), &[1, h])?;
        lstm::lstm(
            rec,
            &self.lstm,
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
}
