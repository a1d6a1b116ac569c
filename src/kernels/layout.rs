//! Data movement (`shaders/layout.wgsl`): batched transpose, column concatenation and a gather
//! of rows.

use super::{dim, expect, f32_dims, ELEMENTWISE_WG, LAYOUT};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::tensor::DType;
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/layout.wgsl`'s parameters: transpose reads `batch`, `rows`, `cols`; concat
    /// writes `rows x cols` into columns `col_offset..` of a `rows x out_cols` output; the
    /// gather writes `rows x cols` from an input of `batch` rows.
    pub struct LayoutParams { batch, rows, cols, out_cols, col_offset }
}

const BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (2, Binding::ReadWrite)];

/// `[B, R, C]` -> `[B, C, R]` (a 2-D input is B = 1).
pub fn transpose(rec: &mut Recorder, input: &Tensor, out: &Tensor) -> Result<()> {
    let op = "transpose";
    input.expect_dtype(op, DType::F32)?;
    let (b, r, c) = match input.shape() {
        [r, c] => (1, *r, *c),
        [b, r, c] => (*b, *r, *c),
        s => {
            return Err(Error::shape(
                op,
                format!(
                    "tensor '{}' has shape {s:?}, expected 2 or 3 dimensions",
                    input.name()
                ),
            ))
        }
    };
    let want: Vec<usize> = if input.shape().len() == 2 {
        vec![c, r]
    } else {
        vec![b, c, r]
    };
    expect(op, out, &want)?;
    let spec = KernelSpec::<LayoutParams>::new(&LAYOUT, "transpose", BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &LayoutParams {
            batch: dim(op, b)?,
            rows: dim(op, r)?,
            cols: dim(op, c)?,
            ..Default::default()
        },
        &[input, out],
        grid,
        0,
    )
}

/// Concatenate `[R, C_i]` inputs along columns into `out [R, sum C_i]`.
pub fn concat_cols(rec: &mut Recorder, inputs: &[&Tensor], out: &Tensor) -> Result<()> {
    let op = "concat";
    let [rows, total] = f32_dims::<2>(op, out)?;
    let mut offset = 0;
    for t in inputs {
        let [r, c] = f32_dims::<2>(op, t)?;
        if r != rows {
            return Err(Error::shape(
                op,
                format!(
                    "input '{}' has {r} rows, output '{}' has {rows}",
                    t.name(),
                    out.name()
                ),
            ));
        }
        offset += c;
    }
    if offset != total {
        return Err(Error::shape(
            op,
            format!(
                "inputs have {offset} columns in all, output '{}' has {total}",
                out.name()
            ),
        ));
    }
    let spec = KernelSpec::<LayoutParams>::new(&LAYOUT, "concat_cols", BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG);
    let mut offset = 0;
    for t in inputs {
        let c = t.shape()[1];
        let grid = grid_1d(rec.ctx(), groups(t.len(), ELEMENTWISE_WG))?;
        rec.dispatch(
            &spec,
            &LayoutParams {
                batch: 1,
                rows: dim(op, rows)?,
                cols: dim(op, c)?,
                out_cols: dim(op, total)?,
                col_offset: dim(op, offset)?,
            },
            &[t, out],
            grid,
            0,
        )?;
        offset += c;
    }
    Ok(())
}

/// `out [R, C]`, row r the row `index[r]` of `input [N, C]` (`index` a u32 tensor `[R]`, each
/// below N, which the caller checks: the shader reads row N - 1 for one that is not, never
/// past the input).
pub fn gather_rows(rec: &mut Recorder, input: &Tensor, index: &Tensor, out: &Tensor) -> Result<()> {
    let op = "gather_rows";
    let [n, c] = f32_dims::<2>(op, input)?;
    let [r, _] = f32_dims::<2>(op, out)?;
    expect(op, out, &[r, c])?;
    super::expect_u32(op, index, &[r])?;
    let spec = KernelSpec::<LayoutParams>::new(&LAYOUT, "gather_rows", GATHER_BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &LayoutParams {
            batch: dim(op, n)?,
            rows: dim(op, r)?,
            cols: dim(op, c)?,
            ..Default::default()
        },
        &[input, out, index],
        grid,
        (8 * out.len() + 4 * r) as u64,
    )
}

const GATHER_BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::ReadWrite),
    (3, Binding::Read),
];
