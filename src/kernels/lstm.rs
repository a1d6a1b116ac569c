//! A unidirectional LSTM layer over a whole sequence: the input projection for all steps as one
//! matmul, then the recurrent steps in chunks, one dispatch per chunk (`shaders/lstm.wgsl`).

use super::{
    dim, expect, f32_dims, matmul, within_budget, within_workgroup_memory, ITERATIONS_PER_DISPATCH,
    LSTM,
};
use crate::error::{Error, Result};
use crate::gpu::{Binding, Context, KernelFamily, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/lstm.wgsl`'s parameters: the steps of this chunk, the batch, and the chunk's
    /// first step.
    pub struct LstmParams { steps, batch, t0 }
}

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (5, Binding::ReadWrite),
    (6, Binding::ReadWrite),
    (7, Binding::ReadWrite),
];

/// `main_cpu`'s: the re-laid recurrent weights (binding 8) in place of `w_hh` (2).
const CPU_BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (8, Binding::Read),
    (5, Binding::ReadWrite),
    (6, Binding::ReadWrite),
    (7, Binding::ReadWrite),
];

/// Threads of the recurrent workgroup (one workgroup per sequence in the batch).
pub const RECURRENT_WG: u32 = 256;

/// Lanes of `main_cpu`'s workgroup: one SIMD group of a software adapter (8 f32 in 256 bits).
pub const CPU_WG: u32 = 8;

/// Loop iterations one `main_cpu` lane runs per step for hidden size `h`: its units, each a
/// loop over `h / 4` vec4s of h.
pub fn cpu_iterations_per_step(h: usize) -> usize {
    h.div_ceil(CPU_WG as usize) * (h / 4 + 4)
}

/// Loop iterations one invocation runs per recurrent step for hidden size `h`: each of its
/// `ceil(4h / RECURRENT_WG)` gate rows is a dot product of `h`, plus the loops around them.
pub fn iterations_per_step(h: usize) -> usize {
    (4 * h).div_ceil(RECURRENT_WG as usize) * (h + 8)
}

/// Steps per recurrent dispatch for hidden size `h`, so that no invocation runs past
/// [`ITERATIONS_PER_DISPATCH`].
pub fn steps_per_dispatch(h: usize) -> usize {
    (ITERATIONS_PER_DISPATCH / iterations_per_step(h)).max(1)
}

/// One layer's weights in PyTorch's layout, gates ordered i, f, g, o.
#[derive(Debug, Clone)]
pub struct LstmWeights {
    pub input: usize,
    pub hidden: usize,
    /// `[4H, I]`
    pub w_ih: Tensor,
    /// `[4H, H]`
    pub w_hh: Tensor,
    /// `[4H]`: `b_ih + b_hh`, summed once at upload since both are added to every step.
    pub bias: Tensor,
    /// On a software adapter (`KernelFamily::Cpu`) with H a multiple of 4: `w_hh` re-laid as
    /// `[H (unit), H (k), 4 (gate)]`, so that one vec4 load gives a unit's four gate weights.
    pub w_units: Option<Tensor>,
}

impl LstmWeights {
    /// Upload PyTorch's `weight_ih_l0`, `weight_hh_l0`, `bias_ih_l0`, `bias_hh_l0`.
    pub fn upload(
        ctx: &Context,
        name: &str,
        input: usize,
        hidden: usize,
        w_ih: &[f32],
        w_hh: &[f32],
        b_ih: &[f32],
        b_hh: &[f32],
    ) -> Result<Self> {
        let g = 4 * hidden;
        for (what, len, want) in [("bias_ih", b_ih.len(), g), ("bias_hh", b_hh.len(), g)] {
            if len != want {
                return Err(Error::shape(
                    "lstm",
                    format!("{name}.{what} has {len} values, expected {want}"),
                ));
            }
        }
        let bias: Vec<f32> = b_ih.iter().zip(b_hh).map(|(a, b)| a + b).collect();
        let w_units = if ctx.kernels == KernelFamily::Cpu && hidden.is_multiple_of(4) {
            if w_hh.len() != g * hidden {
                return Err(Error::shape(
                    "lstm",
                    format!(
                        "{name}.weight_hh has {} values, expected {}",
                        w_hh.len(),
                        g * hidden
                    ),
                ));
            }
            let mut units = vec![0.0; g * hidden];
            for j in 0..hidden {
                for k in 0..hidden {
                    for gate in 0..4 {
                        units[(j * hidden + k) * 4 + gate] = w_hh[(gate * hidden + j) * hidden + k];
                    }
                }
            }
            Some(ctx.upload(
                &format!("{name}.weight_hh_units"),
                &[hidden, hidden, 4],
                &units,
            )?)
        } else {
            None
        };
        Ok(LstmWeights {
            input,
            hidden,
            w_ih: ctx.upload(&format!("{name}.weight_ih"), &[g, input], w_ih)?,
            w_hh: ctx.upload(&format!("{name}.weight_hh"), &[g, hidden], w_hh)?,
            bias: ctx.upload(&format!("{name}.bias"), &[g], &bias)?,
            w_units,
        })
    }
}

/// Run the layer on `x [T, B, I]` from zeros (a stream's single steps are
/// [`super::lstm_step::lstm_step`]).
/// `gates [T, B, 4H]` is scratch; outputs: `y [T, B, H]`, final `h_n`, `c_n` `[B, H]`.
pub fn lstm(
    rec: &mut Recorder,
    w: &LstmWeights,
    x: &Tensor,
    gates: &Tensor,
    y: &Tensor,
    h_n: &Tensor,
    c_n: &Tensor,
) -> Result<()> {
    let op = "lstm";
    let [t, b, i] = f32_dims::<3>(op, x)?;
    if i != w.input {
        return Err(Error::shape(
            op,
            format!(
                "input '{}' has {i} features, the layer expects {}",
                x.name(),
                w.input
            ),
        ));
    }
    let h = w.hidden;
    expect(op, gates, &[t, b, 4 * h])?;
    expect(op, y, &[t, b, h])?;
    expect(op, h_n, &[b, h])?;
    expect(op, c_n, &[b, h])?;
    let limits = &rec.ctx().limits;
    // `shaders/lstm.wgsl`'s workgroup arrays: gates (4 HID), h and c (HID each), as f32.
    within_workgroup_memory(
        rec.ctx(),
        (6 * h * 4) as u64,
        &format!("an LSTM with hidden size {h} (its state lives in workgroup memory)"),
    )?;
    if b as u64 > limits.max_compute_workgroups_per_dimension as u64 {
        return Err(Error::TooLarge {
            what: format!("an LSTM batch of {b}"),
            size: b as u64,
            limit: limits.max_compute_workgroups_per_dimension as u64,
            limit_name: "max_compute_workgroups_per_dimension",
        });
    }
    // Chunking cannot split a step: a wider layer would run past the budget in one step.
    within_budget(
        op,
        iterations_per_step(h),
        &format!("an LSTM with hidden size {h}, one recurrent step"),
    )?;
    matmul::linear(
        rec,
        &x.reshaped(&[t * b, i])?,
        &w.w_ih,
        Some(&w.bias),
        false,
        &gates.reshaped(&[t * b, 4 * h])?,
    )?;
    let (spec, chunk, recurrent) = match &w.w_units {
        Some(units) => (
            KernelSpec::<LstmParams>::new(&LSTM, "main_cpu", CPU_BINDINGS),
            (ITERATIONS_PER_DISPATCH / cpu_iterations_per_step(h)).max(1),
            units,
        ),
        None => (
            KernelSpec::<LstmParams>::new(&LSTM, "main", BINDINGS),
            steps_per_dispatch(h),
            &w.w_hh,
        ),
    };
    let spec = spec
        .with_u32("HID", dim(op, h)?)
        .with_u32("WG", RECURRENT_WG)
        .with_u32("CPU_WG", CPU_WG);
    for t0 in (0..t).step_by(chunk) {
        let steps = chunk.min(t - t0);
        let flops = (steps * b * (2 * 4 * h * h + 10 * h)) as u64;
        let params = LstmParams {
            steps: dim(op, steps)?,
            batch: dim(op, b)?,
            t0: dim(op, t0)?,
        };
        rec.dispatch(
            &spec,
            &params,
            &[gates, recurrent, y, h_n, c_n],
            [b as u32, 1, 1],
            flops,
        )?;
    }
    Ok(())
}
