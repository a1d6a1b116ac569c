//! Data movement (`shaders/layout.wgsl`): batched transpose and column concatenation.

use super::{dim, expect, ELEMENTWISE_WG, LAYOUT};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

const BINDINGS: &[(u32, Binding)] = &[(1, Binding::Read), (2, Binding::ReadWrite)];

/// `[B, R, C]` -> `[B, C, R]` (a 2-D input is B = 1).
pub fn transpose(rec: &mut Recorder, input: &Tensor, out: &Tensor) -> Result<()> {
    let op = "transpose";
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
    let spec = KernelSpec::new(&LAYOUT, "transpose", BINDINGS).with_u32("WG", ELEMENTWISE_WG);
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &[dim(op, b)?, dim(op, r)?, dim(op, c)?, 0, 0],
        &[input, out],
        grid,
        0,
    )
}

/// Concatenate `[R, C_i]` inputs along columns into `out [R, sum C_i]`.
pub fn concat_cols(rec: &mut Recorder, inputs: &[&Tensor], out: &Tensor) -> Result<()> {
    let op = "concat";
    let [rows, total] = out.dims::<2>(op)?;
    let mut offset = 0;
    for t in inputs {
        let [r, c] = t.dims::<2>(op)?;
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
    let spec = KernelSpec::new(&LAYOUT, "concat_cols", BINDINGS).with_u32("WG", ELEMENTWISE_WG);
    let mut offset = 0;
    for t in inputs {
        let c = t.shape()[1];
        let grid = grid_1d(rec.ctx(), groups(t.len(), ELEMENTWISE_WG))?;
        rec.dispatch(
            &spec,
            &[
                1,
                dim(op, rows)?,
                dim(op, c)?,
                dim(op, total)?,
                dim(op, offset)?,
            ],
            &[t, out],
            grid,
            0,
        )?;
        offset += c;
    }
    Ok(())
}
