//! One streaming step of a one-layer LSTM for a batch of rows (`shaders/lstm_step.wgsl`), a row
//! being one stream of one ensemble member as in `kernels/stream.rs`, whose [`StepTable`] says
//! which rows take the step; and the layout of its weights, every member's stacked.

use super::lstm::LstmWeights;
use super::stream::{one_row, StepTable, WG};
use super::{dim, expect, within_budget, LSTM_STEP};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/lstm_step.wgsl`'s parameters (its sizes are constants): the step's first entry
    /// in the table (`site`), and for the layout where the member's block starts (`base`).
    pub struct LstmStepParams { site, base }
}

const LSTM_LAYOUT_BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (3, Binding::Read),
    (4, Binding::ReadWrite),
];
const LSTM_BINDINGS: &[(u32, Binding)] = &[
    (4, Binding::ReadWrite),
    (5, Binding::Read),
    (6, Binding::Read),
    (7, Binding::Read),
    (8, Binding::Read),
    (9, Binding::ReadWrite),
];

/// `shaders/lstm_step.wgsl`'s kernel `op` for `input` inputs and `hidden` units, which are its
/// constants: loops bounded by parameters ran the step 90 times slower on lavapipe.
fn lstm_spec(
    op: &'static str,
    bindings: &'static [(u32, Binding)],
    input: usize,
    hidden: usize,
) -> Result<KernelSpec<LstmStepParams>> {
    Ok(KernelSpec::<LstmStepParams>::new(&LSTM_STEP, op, bindings)
        .with_u32("WG", WG)
        .with_u32("IN", dim(op, input)?)
        .with_u32("HID", dim(op, hidden)?))
}

/// An LSTM's weights as [`lstm_step`] reads them, every member's stacked: for member m and
/// unit j, `[I + H + 1]` vec4s of its four gates' weights, W_ih's columns, W_hh's, then the
/// bias.
pub struct StepLstm {
    pub tensor: Tensor,
    pub input: usize,
    pub hidden: usize,
}

/// Loop iterations of one `lstm_step` invocation: a vec4 per input and per hidden unit, and
/// each loop's final test.
pub fn lstm_step_iterations(input: usize, hidden: usize) -> usize {
    input + hidden + 2
}

/// The same LSTM of each member in [`lstm_step`]'s layout, made on the GPU (once, when a
/// session's first stream starts).
pub fn step_lstm(rec: &mut Recorder, lstms: &[&LstmWeights], name: &str) -> Result<StepLstm> {
    let op = "lstm_step_layout";
    let Some(first) = lstms.first() else {
        return Err(Error::shape(
            op,
            format!("'{name}' stacks no member's weights"),
        ));
    };
    let (i, h) = (first.input, first.hidden);
    let block = h * (i + h + 1) * 4;
    let tensor = rec.ctx().zeros(name, &[lstms.len(), h, i + h + 1, 4])?;
    let spec = lstm_spec(op, LSTM_LAYOUT_BINDINGS, i, h)?;
    let grid = grid_1d(rec.ctx(), groups(block, WG))?;
    for (m, w) in lstms.iter().enumerate() {
        expect(op, &w.w_ih, &[4 * h, i])?;
        expect(op, &w.w_hh, &[4 * h, h])?;
        expect(op, &w.bias, &[4 * h])?;
        let params = LstmStepParams {
            base: dim(op, m * block)?,
            ..Default::default()
        };
        rec.dispatch(
            &spec,
            &params,
            &[&w.w_ih, &w.w_hh, &w.bias, &tensor],
            grid,
            0,
        )?;
    }
    Ok(StepLstm {
        tensor,
        input: i,
        hidden: h,
    })
}

/// One LSTM step for each row that takes step `site` of the table (an entry
/// [`StepTable::step`] returned): from its input `x [rows, I]` and its `[h, c]` in
/// `hc_in [rows, 2H]`, its new `[h, c]` into `hc_out` and h into `y [rows, H]`, with its
/// member's weights ([`step_lstm`]). A row that does not take it has its h and c copied from
/// `hc_in` to `hc_out` (a step reads one copy of the state and writes the other), and its `y`
/// left.
#[allow(clippy::too_many_arguments)]
pub fn lstm_step(
    rec: &mut Recorder,
    table: &StepTable,
    site: u32,
    w: &StepLstm,
    x: &Tensor,
    hc_in: &Tensor,
    hc_out: &Tensor,
    y: &Tensor,
) -> Result<()> {
    let op = "lstm_step";
    let (rows, i, h) = (table.rows(), w.input, w.hidden);
    expect(op, &w.tensor, &[table.members(), h, i + h + 1, 4])?;
    expect(op, x, &[rows, i])?;
    expect(op, hc_in, &[rows, 2 * h])?;
    expect(op, hc_out, &[rows, 2 * h])?;
    expect(op, y, &[rows, h])?;
    within_budget(
        op,
        lstm_step_iterations(i, h),
        &format!("a streaming LSTM step of {i} inputs and {h} units"),
    )?;
    let spec = lstm_spec(op, LSTM_BINDINGS, i, h)?;
    let params = LstmStepParams {
        site,
        ..Default::default()
    };
    rec.dispatch(
        &spec,
        &params,
        &[y, table.tensor(), x, &w.tensor, hc_in, hc_out],
        one_row(groups(h, WG), rows),
        (table.taken(site) * (2 * 4 * h * (i + h) + 10 * h)) as u64,
    )
}
