//! Intermediate buffers, in two kinds.
//!
//! - **Leased** ([`BufferPool::lease`]): an intermediate holds a buffer for as long as it
//!   lives, as ratchet's allocator does. Its last handle dropped (the encoding code is done
//!   with it; recorded ops keep the buffer but not the lease), the buffer goes back to the
//!   pool, and a later intermediate of the same run may take it: ops run in the order they were
//!   recorded, so the later one writes after the earlier one's last read. The pool then holds
//!   about as much as lives at once, not every intermediate of every member and speed. A run
//!   asks for the same sizes in the same order as the last one of its length, and the choice is
//!   deterministic (the smallest free buffer that fits), so it gets the same buffers, and every
//!   cached bind group with them.
//! - **Named** ([`BufferPool::get`]): what the host writes (inputs, index tables). A queue
//!   write runs before the submit's first op, so it must not land in a buffer that an earlier
//!   op of the same submit still uses; a named buffer is that name's alone, kept between runs.
//!
//! Either is viewed with the shape asked for where it fits (a shorter trial, a run at another
//! speed); kernels read only what their parameters say, so a view's spare tail is never
//! touched.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::error::Result;
use crate::gpu::tensor::DType;
use crate::gpu::{Context, Tensor};

/// The buffers made for leases, whether a lease holds each, and the tape: which buffer each
/// lease of the last run took, in order.
#[derive(Default)]
struct Leasable {
    buffers: Vec<(Tensor, bool)>,
    tape: Vec<usize>,
    at: usize,
}

type Shared = Arc<Mutex<Leasable>>;

fn lock(l: &Shared) -> std::sync::MutexGuard<'_, Leasable> {
    l.lock().unwrap_or_else(|e| e.into_inner())
}

#[derive(Default)]
pub struct BufferPool {
    buffers: HashMap<String, Tensor>,
    leasable: Shared,
}

/// A leased buffer's claim: dropped with the last handle of its lease, it frees the buffer.
#[derive(Debug)]
pub(crate) struct Lease {
    index: usize,
    leasable: Shared,
}

impl std::fmt::Debug for Leasable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} leasable buffers", self.buffers.len())
    }
}

impl Drop for Lease {
    fn drop(&mut self) {
        lock(&self.leasable).buffers[self.index].1 = false;
    }
}

impl BufferPool {
    /// The f32 buffer `name` viewed with `shape`.
    pub fn get(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::F32)
    }

    /// The u32 buffer `name` viewed with `shape`.
    pub fn get_u32(&mut self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.get_typed(ctx, name, shape, DType::U32)
    }

    /// A run begins: its leases replay the last run's, each taking the buffer the same lease
    /// took then while it is free and fits. A run that asks for what the last one asked, in
    /// the same order, so gets the same buffers (each was free at that point then, and leases
    /// are given back in the same order), and with them every cached bind group.
    pub fn begin(&mut self) {
        lock(&self.leasable).at = 0;
    }

    /// An f32 intermediate `name` of `shape`, leased for as long as a handle of it lives. The
    /// host must not write it (a named buffer is for that).
    pub fn lease(&self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.lease_typed(ctx, name, shape, DType::F32)
    }

    /// [`BufferPool::lease`] for u32 values.
    pub fn lease_u32(&self, ctx: &Context, name: &str, shape: &[usize]) -> Result<Tensor> {
        self.lease_typed(ctx, name, shape, DType::U32)
    }

    fn get_typed(
        &mut self,
        ctx: &Context,
        name: &str,
        shape: &[usize],
        dtype: DType,
    ) -> Result<Tensor> {
        if let Some(t) = self.buffers.get(name).filter(|t| t.dtype() == dtype) {
            if let Some(v) = t.view(shape) {
                return Ok(v);
            }
        }
        let t = new_buffer(ctx, name, shape, dtype)?;
        self.buffers.insert(name.to_string(), t.clone());
        Ok(t)
    }

    /// The tape's buffer for this lease if it is free and fits; else the smallest free one
    /// that fits (the first made of equals); else a new one, in place of the largest free one
    /// this run has not used (all too small), so that the pool holds about as many buffers as
    /// a run leases at once.
    fn lease_typed(
        &self,
        ctx: &Context,
        name: &str,
        shape: &[usize],
        dtype: DType,
    ) -> Result<Tensor> {
        let need: usize = shape.iter().product();
        let mut l = lock(&self.leasable);
        let free = |(t, busy): &(Tensor, bool)| !busy && t.dtype() == dtype;
        let fits = |b: &(Tensor, bool)| free(b) && b.0.capacity() >= need;
        let taped = l.tape.get(l.at).copied().filter(|&i| fits(&l.buffers[i]));
        let index = match taped {
            Some(i) => i,
            None => {
                let smallest = (0..l.buffers.len())
                    .filter(|&i| fits(&l.buffers[i]))
                    .min_by_key(|&i| (l.buffers[i].0.capacity(), i));
                let index = match smallest {
                    Some(i) => i,
                    None => {
                        let made = (new_buffer(ctx, name, shape, dtype)?, false);
                        // Not one this run has used: its tape must stay true for the next.
                        let used = &l.tape[..l.at.min(l.tape.len())];
                        let largest = (0..l.buffers.len())
                            .filter(|&i| free(&l.buffers[i]) && !used.contains(&i))
                            .max_by_key(|&i| (l.buffers[i].0.capacity(), usize::MAX - i));
                        match largest {
                            Some(i) => {
                                l.buffers[i] = made;
                                i
                            }
                            None => {
                                l.buffers.push(made);
                                l.buffers.len() - 1
                            }
                        }
                    }
                };
                let at = l.at;
                l.tape.truncate(at);
                l.tape.push(index);
                index
            }
        };
        l.at += 1;
        l.buffers[index].1 = true;
        let lease = Arc::new(Lease {
            index,
            leasable: self.leasable.clone(),
        });
        Ok(l.buffers[index]
            .0
            .leased(name, shape, lease)
            .expect("a buffer that fits, or one made for the shape"))
    }
}

fn new_buffer(ctx: &Context, name: &str, shape: &[usize], dtype: DType) -> Result<Tensor> {
    match dtype {
        DType::F32 => ctx.zeros(name, shape),
        DType::U32 => ctx.zeros_u32(name, shape),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gpu::ContextOptions;

    /// Bytes of the buffers made for leases, free or not.
    fn leasable_bytes(pool: &BufferPool) -> u64 {
        let l = lock(&pool.leasable);
        l.buffers.iter().map(|(t, _)| t.capacity() as u64 * 4).sum()
    }

    #[test]
    fn a_buffer_is_free_once_its_last_handle_goes_and_a_run_replays_the_last() {
        let Ok(ctx) = Context::new(&ContextOptions::from_env()) else {
            return;
        };
        let mut pool = BufferPool::default();
        let a = pool.lease(&ctx, "a", &[100]).unwrap();
        let b = pool.lease(&ctx, "b", &[40]).unwrap();
        let (ia, ib) = (a.buffer_id(), b.buffer_id());
        assert_ne!(ia, ib, "two live leases never share");
        let view = a.view(&[10]).unwrap();
        drop(a);
        // A view keeps the lease: a third buffer.
        let c = pool.lease(&ctx, "c", &[10]).unwrap();
        let ic = c.buffer_id();
        assert!(![ia, ib].contains(&ic));
        drop((view, b, c));
        // Off the tape: the smallest free one that fits; a recorded op's copy holds no lease.
        let d = pool.lease(&ctx, "d", &[30]).unwrap();
        assert_eq!((d.buffer_id(), d.name(), d.shape()), (ib, "d", &[30][..]));
        let op = d.unleased();
        drop(d);
        assert_eq!(
            pool.lease(&ctx, "e", &[20]).unwrap().buffer_id(),
            op.buffer_id()
        );
        // None fits: a new one in place of the largest free one a run has not used.
        pool.begin();
        let held = pool.lease(&ctx, "f", &[90]).unwrap();
        let big = pool.lease(&ctx, "big", &[500]).unwrap();
        assert!(![ia, ib, ic].contains(&big.buffer_id()));
        assert_eq!(leasable_bytes(&pool), (100 + 500 + 10) * 4);
        drop((held, big));
        // A run that asks as the last did gets its buffers, whatever a best fit would take.
        let run = |pool: &mut BufferPool| {
            pool.begin();
            let x = pool.lease(&ctx, "x", &[8]).unwrap();
            let y = pool.lease(&ctx, "y", &[8]).unwrap();
            let ids = [x.buffer_id(), y.buffer_id()];
            drop(x);
            [
                ids[0],
                ids[1],
                pool.lease(&ctx, "z", &[200]).unwrap().buffer_id(),
            ]
        };
        let first = run(&mut pool);
        assert_eq!(run(&mut pool), first);
        assert_eq!(pool.lease_u32(&ctx, "u", &[5]).unwrap().dtype(), DType::U32);
    }
}
