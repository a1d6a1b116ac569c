//! One LSTM's streaming state for a batch of streams (an arm's LSTM beside its ED-TCN, or
//! one at an ED-TCN's bottleneck): h and c twice, so that a step reads one copy and writes the
//! other, with a count of the steps the GPU has taken.

use std::cell::Cell;

use crate::error::Result;
use crate::gpu::{Context, Recorder, Tensor};
use crate::kernels::lstm_step::{self, StepLstm};
use crate::kernels::stream::StepTable;

/// One LSTM's streaming state: its input at this step, `[h, c]` twice (a step reads one copy and
/// writes the other), and its output, a row of each per row of the batch.
pub(super) struct LstmState {
    /// `[rows, I]`
    pub(super) x: Tensor,
    /// `[rows, 2H]`: h, then c.
    pub(super) hc: [Tensor; 2],
    /// `[rows, H]`
    pub(super) y: Tensor,
    /// Batched steps submitted, and recorded since (not yet submitted): the next reads copy
    /// `(steps + pending) % 2`. A recording that fails before its submit is
    /// [`LstmState::settle`]d away, so the next step reads the copy the GPU last wrote.
    steps: Cell<usize>,
    pending: Cell<usize>,
}

impl LstmState {
    pub(super) fn new(
        ctx: &Context,
        name: &str,
        rows: usize,
        input: usize,
        hidden: usize,
    ) -> Result<LstmState> {
        let z = |s: &str, shape: &[usize]| ctx.zeros(&format!("{name}.{s}"), shape);
        Ok(LstmState {
            x: z("x", &[rows, input])?,
            hc: [
                z("hc0", &[rows, 2 * hidden])?,
                z("hc1", &[rows, 2 * hidden])?,
            ],
            y: z("y", &[rows, hidden])?,
            steps: Cell::new(0),
            pending: Cell::new(0),
        })
    }

    /// Rows `rows` start again: their h and c are zeros (both copies, whichever the next step
    /// reads).
    pub(super) fn zero(&self, ctx: &Context, rows: &[usize]) -> Result<()> {
        let n = self.hc[0].shape()[1];
        let zeros = vec![0.0; n];
        for &r in rows {
            for t in &self.hc {
                ctx.write_at(t, r * n, &zeros)?;
            }
        }
        Ok(())
    }

    /// One step of the rows that take step `site` of the table, from the state their last
    /// step left (zeros after [`LstmState::zero`]); the others' h and c are carried over.
    pub(super) fn step(
        &self,
        rec: &mut Recorder,
        table: &StepTable,
        site: u32,
        w: &StepLstm,
    ) -> Result<()> {
        let n = self.steps.get() + self.pending.get();
        let (read, write) = (&self.hc[n % 2], &self.hc[(n + 1) % 2]);
        lstm_step::lstm_step(rec, table, site, w, &self.x, read, write, &self.y)?;
        self.pending.set(self.pending.get() + 1);
        Ok(())
    }

    /// The steps recorded since the last settle are submitted (`submitted`), or were never.
    pub(super) fn settle(&self, submitted: bool) {
        if submitted {
            self.steps.set(self.steps.get() + self.pending.get());
        }
        self.pending.set(0);
    }

    /// Which copy of h and c the next step reads.
    #[cfg(test)]
    pub(super) fn reads(&self) -> usize {
        (self.steps.get() + self.pending.get()) % 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::ContextOptions;
    use crate::kernels::lstm::LstmWeights;
    use crate::kernels::stream::Place;

    #[test]
    fn a_recorded_step_that_is_never_submitted_does_not_turn_the_copies() {
        let Ok(ctx) = Context::new(&ContextOptions::from_env()) else {
            return;
        };
        let (i, h) = (3, 4);
        let z = |n: usize| vec![0.0; n];
        let w = LstmWeights::upload(
            &ctx,
            "w",
            i,
            h,
            &z(4 * h * i),
            &z(4 * h * h),
            &z(4 * h),
            &z(4 * h),
        )
        .unwrap();
        let mut rec = Recorder::new(&ctx);
        let w = lstm_step::step_lstm(&mut rec, &[&w], "w.step").unwrap();
        rec.submit().unwrap();
        let state = LstmState::new(&ctx, "l", 1, i, h).unwrap();
        let mut table = StepTable::new(&ctx, "t", (1, 1), 1).unwrap();
        let step = |table: &mut StepTable| {
            table.clear();
            let site = table.step("lstm", &[Some(Place::default())]).unwrap();
            let mut rec = Recorder::new(&ctx);
            state.step(&mut rec, table, site, &w).unwrap();
        };
        step(&mut table);
        assert_eq!(state.reads(), 1, "the next step reads what this one writes");
        state.settle(false);
        assert_eq!(
            state.reads(),
            0,
            "not submitted: the copy the GPU last wrote"
        );
        step(&mut table);
        state.settle(true);
        step(&mut table);
        state.settle(false);
        assert_eq!(state.reads(), 1);
    }
}
