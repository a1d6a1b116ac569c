//! Kernel micro-benchmarks: one representative MRG-Net-sized shape per kernel, timed on the
//! current adapter with each kernel family (`KernelFamily`), the families alternating run by
//! run so that a slow phase of a noisy machine hits both. Medians over several runs, with the
//! FLOPs taken from the kernels' own counters.

use std::time::Instant;

use crate::error::Result;
use crate::gpu::{Context, Recorder, Tensor};
use crate::kernels::conv::{self, ConvGeometry, TemporalPadding};
use crate::kernels::lstm::{self, LstmWeights};
use crate::kernels::rgcn::{self, RelGraph};
use crate::kernels::{head, matmul, pool, tcn};
use crate::rng::Rng;

/// One row of the benchmark table: a kernel on one family's device.
#[derive(Debug, Clone)]
pub struct BenchRow {
    /// `gpu` or `cpu` (`KernelFamily::name`).
    pub family: &'static str,
    pub kernel: &'static str,
    pub shape: String,
    pub flops: u64,
    pub median_ms: f64,
    pub min_ms: f64,
    pub max_ms: f64,
}

impl BenchRow {
    pub fn gflops(&self) -> f64 {
        self.flops as f64 / (self.median_ms * 1e6)
    }
}

type RecordFn = Box<dyn Fn(&mut Recorder) -> Result<()>>;

struct Setup {
    kernel: &'static str,
    shape: String,
    run: RecordFn,
}

fn rand_tensor(ctx: &Context, rng: &mut Rng, name: &str, shape: &[usize]) -> Result<Tensor> {
    let n = shape.iter().product();
    ctx.upload(name, shape, &rng.vec_scaled(n, 0.5))
}

fn setups(ctx: &Context) -> Result<Vec<Setup>> {
    let mut rng = Rng::new(7);
    let mut v = Vec::new();

    let (m, k, n) = (256, 256, 256);
    let (x, w, b, y) = (
        rand_tensor(ctx, &mut rng, "x", &[m, k])?,
        rand_tensor(ctx, &mut rng, "w", &[n, k])?,
        rand_tensor(ctx, &mut rng, "b", &[n])?,
        ctx.zeros("y", &[m, n])?,
    );
    v.push(Setup {
        kernel: "linear",
        shape: format!("{m}x{k} * {k}x{n}"),
        run: Box::new(move |r| matmul::linear(r, &x, &w, Some(&b), true, &y)),
    });

    let g = ConvGeometry::conv2d([1, 64, 28, 28], 64, [3, 3], 1, 1)?;
    let (x, w, y) = (
        rand_tensor(ctx, &mut rng, "x", &g.input_shape())?,
        rand_tensor(ctx, &mut rng, "w", &g.weight_shape())?,
        ctx.zeros("y", &g.output_shape())?,
    );
    v.push(Setup {
        kernel: "conv2d",
        shape: "64->64 3x3/1 on 28x28".into(),
        run: Box::new(move |r| conv::conv2d(r, &g, &x, &w, None, None, true, &y)),
    });

    let t = 200;
    let (x, w, b, y) = (
        rand_tensor(ctx, &mut rng, "x", &[1, 64, t])?,
        rand_tensor(ctx, &mut rng, "w", &[96, 64, 51])?,
        rand_tensor(ctx, &mut rng, "b", &[96])?,
        ctx.zeros("y", &[1, 96, t])?,
    );
    v.push(Setup {
        kernel: "conv1d",
        shape: format!("64->96 k51 same, T={t}"),
        run: Box::new(move |r| conv::conv1d(r, TemporalPadding::Same, &x, &w, Some(&b), false, &y)),
    });

    // The shipped offline model's first video convolution: 128 features, 64 channels, 33 taps,
    // Suturing_B001's 618 samples at 3.3 Hz.
    let t = 618;
    let (x, w, b, y) = (
        rand_tensor(ctx, &mut rng, "x", &[1, 128, t])?,
        rand_tensor(ctx, &mut rng, "w", &[64, 128, 33])?,
        rand_tensor(ctx, &mut rng, "b", &[64])?,
        ctx.zeros("y", &[1, 64, t])?,
    );
    v.push(Setup {
        kernel: "conv1d",
        shape: format!("128->64 k33 same, T={t}"),
        run: Box::new(move |r| conv::conv1d(r, TemporalPadding::Same, &x, &w, Some(&b), true, &y)),
    });

    let (x, y) = (
        rand_tensor(ctx, &mut rng, "x", &[1, 64, 112, 112])?,
        ctx.zeros("y", &[1, 64, 56, 56])?,
    );
    v.push(Setup {
        kernel: "max_pool2d",
        shape: "64x112x112 3x3/2".into(),
        run: Box::new(move |r| pool::max_pool2d(r, &x, 3, 2, 1, &y)),
    });

    let t = 2000;
    let (x, y) = (
        rand_tensor(ctx, &mut rng, "x", &[1, 128, t])?,
        ctx.zeros("y", &[1, 128, t])?,
    );
    v.push(Setup {
        kernel: "channel_norm",
        shape: format!("128 x T={t}"),
        run: Box::new(move |r| tcn::channel_norm(r, &x, &y)),
    });

    let (t, hid) = (500, 64);
    let lw = LstmWeights::upload(
        ctx,
        "lstm",
        13,
        hid,
        &rng.vec_scaled(4 * hid * 13, 0.3),
        &rng.vec_scaled(4 * hid * hid, 0.3),
        &rng.vec(4 * hid),
        &rng.vec(4 * hid),
    )?;
    let x = rand_tensor(ctx, &mut rng, "x", &[t, 1, 13])?;
    let (gates, y, hn, cn) = (
        ctx.zeros("gates", &[t, 1, 4 * hid])?,
        ctx.zeros("y", &[t, 1, hid])?,
        ctx.zeros("hn", &[1, hid])?,
        ctx.zeros("cn", &[1, hid])?,
    );
    v.push(Setup {
        kernel: "lstm",
        shape: format!("13->{hid}, T={t}"),
        run: Box::new(move |r| lstm::lstm(r, &lw, &x, &gates, &y, &hn, &cn)),
    });

    let (t, f) = (1000, 64);
    let graph = RelGraph::mrg_net().upload(ctx)?;
    let (x, bases, coeff, bias) = (
        rand_tensor(ctx, &mut rng, "x", &[t, 3, f])?,
        rand_tensor(ctx, &mut rng, "bases", &[2, f, f])?,
        rand_tensor(ctx, &mut rng, "coeff", &[3, 2])?,
        rand_tensor(ctx, &mut rng, "bias", &[f])?,
    );
    let (w_all, msgs, y) = (
        ctx.zeros("w_all", &[f, 3 * f])?,
        ctx.zeros("msgs", &[3 * t, 3 * f])?,
        ctx.zeros("y", &[t, 3, f])?,
    );
    v.push(Setup {
        kernel: "rgcn",
        shape: format!("{t} graphs x 3 nodes, {f}->{f}, R=3"),
        run: Box::new(move |r| {
            rgcn::rgcn_basis(r, &bases, &coeff, &w_all)?;
            rgcn::rgcn_layer(r, &graph, &x, &w_all, Some(&bias), true, &msgs, &y)
        }),
    });

    let (rows, c) = (5000, 10);
    let (x, p, l) = (
        rand_tensor(ctx, &mut rng, "logits", &[rows, c])?,
        ctx.zeros("p", &[rows, c])?,
        ctx.zeros_u32("l", &[rows])?,
    );
    v.push(Setup {
        kernel: "softmax_argmax",
        shape: format!("{rows}x{c}"),
        run: Box::new(move |r| head::softmax_argmax(r, &x, &p, &l)),
    });
    Ok(v)
}

/// Time every kernel `runs` times on each of `ctxs` (one per kernel family), after one
/// warm-up run each (which also compiles the pipelines), the devices taking turns run by run.
/// `progress` is told each kernel as it starts. Rows come kernel by kernel, in `ctxs`' order.
pub fn bench_kernels(
    ctxs: &[&Context],
    runs: usize,
    mut progress: impl FnMut(&str),
) -> Result<Vec<BenchRow>> {
    let per_ctx = ctxs.iter().map(|c| setups(c)).collect::<Result<Vec<_>>>()?;
    let mut rows = Vec::new();
    for i in 0..per_ctx.first().map_or(0, Vec::len) {
        progress(&format!("{} {}", per_ctx[0][i].kernel, per_ctx[0][i].shape));
        for (ctx, s) in ctxs.iter().zip(&per_ctx) {
            let mut rec = Recorder::new(ctx);
            (s[i].run)(&mut rec)?;
            rec.submit()?;
        }
        let mut times = vec![Vec::with_capacity(runs); ctxs.len()];
        let mut flops = vec![0; ctxs.len()];
        for _ in 0..runs.max(1) {
            for (j, (ctx, s)) in ctxs.iter().zip(&per_ctx).enumerate() {
                let before = ctx.counters.snapshot();
                let start = Instant::now();
                let mut rec = Recorder::new(ctx);
                (s[i].run)(&mut rec)?;
                rec.submit()?;
                times[j].push(start.elapsed().as_secs_f64() * 1e3);
                flops[j] = ctx.counters.snapshot().since(&before).flops;
            }
        }
        for (j, ctx) in ctxs.iter().enumerate() {
            let t = &mut times[j];
            t.sort_by(f64::total_cmp);
            rows.push(BenchRow {
                family: ctx.kernels.name(),
                kernel: per_ctx[j][i].kernel,
                shape: per_ctx[j][i].shape.clone(),
                flops: flops[j],
                median_ms: t[t.len() / 2],
                min_ms: t[0],
                max_ms: t[t.len() - 1],
            });
        }
    }
    Ok(rows)
}

/// Timings of one benchmark stage and the counters of its last run.
#[derive(Debug, Clone)]
pub struct StageRun {
    pub times_ms: Vec<f64>,
    pub counters: crate::gpu::context::CounterSnapshot,
}

/// Run `f` once to warm up (pipelines compile, buffers are allocated), then `runs` times,
/// timing each; the counters (and peak memory) are those of the last run.
pub fn time_stage(
    ctx: &Context,
    runs: usize,
    mut f: impl FnMut() -> Result<()>,
) -> Result<StageRun> {
    f()?;
    let mut times_ms = Vec::with_capacity(runs);
    let mut counters = ctx.counters.snapshot();
    for _ in 0..runs.max(1) {
        ctx.counters.reset_peak();
        let before = ctx.counters.snapshot();
        let start = Instant::now();
        f()?;
        times_ms.push(start.elapsed().as_secs_f64() * 1e3);
        counters = ctx.counters.snapshot().since(&before);
    }
    Ok(StageRun { times_ms, counters })
}
