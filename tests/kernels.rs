//! Every kernel family against its CPU reference on seeded random inputs, over several shapes
//! including awkward ones (not multiples of the tile, T = 1, C = 13, batch 3, stride 2 on odd
//! sizes). Outputs are poisoned with NaN before each dispatch.

mod common;

use common::{assert_close, ctx, families, poisoned, poisoned_u32, TOL};
use mrgnet::kernels::conv::{self, ConvGeometry, TemporalPadding};
use mrgnet::kernels::lstm::{self, LstmWeights};
use mrgnet::kernels::rgcn::{self, Edge, RelGraph};
use mrgnet::kernels::{elementwise, head, layout, lstm_step, matmul, pool, stream, tcn};
use mrgnet::reference;
use mrgnet::rng::Rng;
use mrgnet::{Recorder, Tensor};

fn upload(name: &str, shape: &[usize], data: &[f32]) -> Tensor {
    ctx().upload(name, shape, data).unwrap()
}

/// The f32 outputs read back (u32 ones: `read_u32`).
fn read_all(rec: Recorder, outs: &[&Tensor]) -> Vec<Vec<f32>> {
    let back = rec.finish_read(outs).unwrap();
    back.into_iter().map(|d| d.into_f32().unwrap()).collect()
}

#[test]
fn linear_and_matmul_match_reference() {
    for c in families() {
        linear_and_matmul_on(c);
    }
}

/// On one kernel family's device (the GPU family's tiles, or the CPU family's 8 x 8 blocks).
fn linear_and_matmul_on(c: &'static mrgnet::Context) {
    let family = c.kernels.name();
    let upload = |name: &str, shape: &[usize], data: &[f32]| c.upload(name, shape, data).unwrap();
    let poisoned = |name: &str, shape: &[usize]| c.filled(name, shape, f32::NAN).unwrap();
    let mut rng = Rng::new(1);
    // (M, K, N): tiny, awkward (not multiples of 64 / 16), and a few tiles in each direction;
    // up to GEMV_MAX_ROWS rows take the one-invocation-per-output kernel, beyond it the tiles.
    // A K longer than one dispatch may sum takes several: 5 of gemv's, 5 of the tiles' (in one,
    // lavapipe would end each invocation part way along K, a wrong answer with no NaN in it).
    for &(m, k, n) in &[
        (1, 1, 1),
        (1, 192, 10),
        (3, 13, 5),
        (4, 64, 300),
        (5, 64, 70),
        (65, 70, 129),
        (130, 64, 256),
        (1000, 13, 256),
        (2, 70_000, 3),
        (70, 40_000, 65),
    ] {
        for &(bias, relu) in &[(true, false), (false, true)] {
            let x = rng.vec(m * k);
            let w = rng.vec(n * k);
            let b = rng.vec(n);
            let want = reference::matmul(&x, m, k, &w, n, true, bias.then_some(&b[..]), relu);
            let (tx, tw, tb) = (
                upload("x", &[m, k], &x),
                upload("w", &[n, k], &w),
                upload("b", &[n], &b),
            );
            let out = poisoned("y", &[m, n]);
            let mut rec = Recorder::new(c);
            matmul::linear(&mut rec, &tx, &tw, bias.then_some(&tb), relu, &out).unwrap();
            assert_close(
                &format!("{family}: linear {m}x{k}x{n} bias={bias} relu={relu}"),
                &read_all(rec, &[&out])[0],
                &want,
                TOL,
            );
        }
    }
    // The plain form's long K too: 2 dispatches of gemv's, 3 of the tiles'.
    for &(m, k, n) in &[
        (3, 64, 128),
        (5, 17, 33),
        (67, 64, 192),
        (3, 20_000, 5),
        (66, 20_000, 9),
    ] {
        let a = rng.vec(m * k);
        let b = rng.vec(k * n);
        let want = reference::matmul(&a, m, k, &b, n, false, None, false);
        let out = poisoned("y", &[m, n]);
        let mut rec = Recorder::new(c);
        matmul::matmul(
            &mut rec,
            &upload("a", &[m, k], &a),
            &upload("b", &[k, n], &b),
            None,
            false,
            &out,
        )
        .unwrap();
        assert_close(
            &format!("{family}: matmul {m}x{k}x{n}"),
            &read_all(rec, &[&out])[0],
            &want,
            TOL,
        );
    }
}

fn check_conv2d(
    c: &'static mrgnet::Context,
    rng: &mut Rng,
    input: [usize; 4],
    cout: usize,
    k: usize,
    stride: usize,
    pad: usize,
    residual: bool,
    relu: bool,
) {
    let g = ConvGeometry::conv2d(input, cout, [k, k], stride, pad).unwrap();
    let x = rng.vec(g.input_shape().iter().product());
    let w = rng.vec_scaled(g.weight_shape().iter().product(), 0.2);
    let b = rng.vec(cout);
    let out_len: usize = g.output_shape().iter().product();
    let res = rng.vec(out_len);
    let want = reference::conv(&g, &x, &w, Some(&b), residual.then_some(&res[..]), relu);
    let (tx, tw, tb, tr) = (
        c.upload("x", &g.input_shape(), &x).unwrap(),
        c.upload("w", &g.weight_shape(), &w).unwrap(),
        c.upload("b", &[cout], &b).unwrap(),
        c.upload("res", &g.output_shape(), &res).unwrap(),
    );
    let out = c.filled("y", &g.output_shape(), f32::NAN).unwrap();
    let mut rec = Recorder::new(c);
    conv::conv2d(
        &mut rec,
        &g,
        &tx,
        &tw,
        Some(&tb),
        residual.then_some(&tr),
        relu,
        &out,
    )
    .unwrap();
    assert_close(
        &format!(
            "{}: conv2d {input:?} -> {cout} k{k}/{stride} pad {pad}",
            c.kernels.name()
        ),
        &read_all(rec, &[&out])[0],
        &want,
        TOL,
    );
}

#[test]
fn conv2d_resnet_shapes_match_reference() {
    for c in families() {
        let mut rng = Rng::new(2);
        check_conv2d(c, &mut rng, [3, 3, 33, 31], 8, 7, 2, 3, false, true); // stem, batch 3, odd sizes
        check_conv2d(c, &mut rng, [1, 16, 9, 9], 16, 3, 1, 1, true, true); // basic block, fused residual
        check_conv2d(c, &mut rng, [2, 16, 15, 17], 70, 3, 2, 1, false, true); // stride 2 on odd sizes
        check_conv2d(c, &mut rng, [3, 16, 15, 17], 32, 1, 2, 0, false, false); // 1x1/2 downsample
        check_conv2d(c, &mut rng, [1, 13, 1, 1], 5, 1, 1, 0, false, false); // a single pixel
                                                                            // K = 1,100 x 3 x 3 over 2 dispatches: the residual and ReLU once, after the last.
        check_conv2d(c, &mut rng, [1, 1100, 4, 5], 6, 3, 1, 1, true, true);
        // Rows wider than a block of 128 positions, with padding on both sides.
        check_conv2d(c, &mut rng, [1, 5, 3, 150], 20, 3, 1, 1, false, false);
    }
}

#[test]
fn conv2d_full_size_stem_matches_reference() {
    // The one full-size check: ResNet-18's 7x7/2 stem on a 224x224 frame.
    for c in families() {
        let mut rng = Rng::new(3);
        check_conv2d(c, &mut rng, [1, 3, 224, 224], 64, 7, 2, 3, false, true);
    }
}

#[test]
fn conv1d_same_and_causal_match_reference() {
    for c in families() {
        conv1d_on(c);
    }
}

fn conv1d_on(c: &'static mrgnet::Context) {
    let family = c.kernels.name();
    let upload = |name: &str, shape: &[usize], data: &[f32]| c.upload(name, shape, data).unwrap();
    let poisoned = |name: &str, shape: &[usize]| c.filled(name, shape, f32::NAN).unwrap();
    let mut rng = Rng::new(4);
    // (B, Cin, T, Cout, K): C = 13 kinematics, the ED-TCN's 51-tap kernels, T = 1, even K, and
    // 2,048-channel features (I3D's) under 33 taps, whose K is summed over 8 dispatches.
    for &(b, cin, t, cout, k) in &[
        (1, 13, 37, 64, 51),
        (1, 64, 100, 96, 51),
        (3, 13, 1, 7, 51),
        (2, 128, 20, 64, 4),
        (1, 96, 8, 128, 3),
        (1, 2048, 6, 5, 33),
        (3, 19, 150, 70, 33),
    ] {
        for padding in [TemporalPadding::Same, TemporalPadding::Causal] {
            let g = ConvGeometry::temporal(b, cin, t, cout, k, padding).unwrap();
            let x = rng.vec(b * cin * t);
            let w = rng.vec_scaled(cout * cin * k, 0.1);
            let bias = rng.vec(cout);
            let want = reference::conv(&g, &x, &w, Some(&bias), None, true);
            let out = poisoned("y", &[b, cout, t]);
            let mut rec = Recorder::new(c);
            let (tx, tw, tb) = (
                upload("x", &[b, cin, t], &x),
                upload("w", &[cout, cin, k], &w),
                upload("b", &[cout], &bias),
            );
            conv::conv1d(&mut rec, padding, &tx, &tw, Some(&tb), true, &out).unwrap();
            assert_close(
                &format!("{family}: conv1d {b}x{cin}x{t} -> {cout} k{k} {padding:?}"),
                &read_all(rec, &[&out])[0],
                &want,
                TOL,
            );
        }
    }
}

#[test]
fn causal_conv1d_does_not_see_the_future() {
    // Changing the last input step must leave every earlier output step unchanged.
    let mut rng = Rng::new(5);
    let (cin, t, cout, k) = (13, 30, 8, 51);
    let w = upload("w", &[cout, cin, k], &rng.vec(cout * cin * k));
    let mut x = rng.vec(cin * t);
    let run = |x: &[f32]| {
        let out = poisoned("y", &[1, cout, t]);
        let mut rec = Recorder::new(ctx());
        conv::conv1d(
            &mut rec,
            TemporalPadding::Causal,
            &upload("x", &[1, cin, t], x),
            &w,
            None,
            false,
            &out,
        )
        .unwrap();
        read_all(rec, &[&out]).remove(0)
    };
    let before = run(&x);
    for c in 0..cin {
        x[c * t + t - 1] += 1.0;
    }
    let after = run(&x);
    for co in 0..cout {
        assert_eq!(
            before[co * t..co * t + t - 1],
            after[co * t..co * t + t - 1],
            "channel {co}"
        );
        assert_ne!(before[co * t + t - 1], after[co * t + t - 1]);
    }
}

#[test]
fn pools_match_reference() {
    let mut rng = Rng::new(6);
    for &(b, c, h, w) in &[
        (1, 64, 112, 112),
        (3, 5, 15, 17),
        (1, 1, 1, 1),
        (2, 3, 2, 3),
    ] {
        let x = rng.vec(b * c * h * w);
        let (oh, ow) = (
            pool::max_pool_out(h, 3, 2, 1).unwrap(),
            pool::max_pool_out(w, 3, 2, 1).unwrap(),
        );
        let want = reference::max_pool2d(&x, b * c, h, w, 3, 2, 1);
        let tx = upload("x", &[b, c, h, w], &x);
        let out = poisoned("y", &[b, c, oh, ow]);
        let avg = poisoned("avg", &[b, c]);
        let mut rec = Recorder::new(ctx());
        pool::max_pool2d(&mut rec, &tx, 3, 2, 1, &out).unwrap();
        pool::global_avg_pool(&mut rec, &tx, &avg).unwrap();
        let got = read_all(rec, &[&out, &avg]);
        assert_close(&format!("max_pool2d {b}x{c}x{h}x{w}"), &got[0], &want, 0.0);
        assert_close(
            &format!("global_avg_pool {b}x{c}x{h}x{w}"),
            &got[1],
            &reference::global_avg_pool(&x, b * c, h * w),
            TOL,
        );
    }
}

#[test]
fn tcn_ops_match_reference() {
    let mut rng = Rng::new(7);
    // Odd T: the pooled window at the end is partial; the upsample crops to an odd length.
    for &(b, c, t) in &[(1, 64, 100), (3, 13, 1), (2, 96, 37), (1, 128, 1001)] {
        let x = rng.vec(b * c * t);
        let tx = upload("x", &[b, c, t], &x);
        let up_len = (2 * t).saturating_sub(1).max(1);
        let (norm, up, pooled, shifted) = (
            poisoned("norm", &[b, c, t]),
            poisoned("up", &[b, c, up_len]),
            poisoned("pool", &[b, c, t.div_ceil(2)]),
            poisoned("pool_shifted", &[b, c, t.div_ceil(2)]),
        );
        let mut rec = Recorder::new(ctx());
        tcn::channel_norm(&mut rec, &tx, &norm).unwrap();
        tcn::upsample_time(&mut rec, &tx, 2, &up).unwrap();
        tcn::max_pool_time(&mut rec, &tx, 2, 0, &pooled).unwrap();
        tcn::max_pool_time(&mut rec, &tx, 2, 1, &shifted).unwrap();
        let got = read_all(rec, &[&norm, &up, &pooled, &shifted]);
        assert_close(
            &format!("channel_norm {b}x{c}x{t}"),
            &got[0],
            &reference::channel_norm(&x, b, c, t),
            TOL,
        );
        assert_close(
            &format!("upsample {b}x{c}x{t}"),
            &got[1],
            &reference::upsample_time(&x, b * c, t, 2, up_len),
            0.0,
        );
        assert_close(
            &format!("max_pool_time {b}x{c}x{t}"),
            &got[2],
            &reference::max_pool_time(&x, b * c, t, 2, 0),
            0.0,
        );
        assert_close(
            &format!("max_pool_time shifted {b}x{c}x{t}"),
            &got[3],
            &reference::max_pool_time(&x, b * c, t, 2, 1),
            0.0,
        );
    }
}

#[test]
fn stream_steps_match_reference() {
    let mut rng = Rng::new(11);
    // Kernel 1, 5 and 51; an encoder ring (up 1) and a decoder ring (up 2); outputs beyond one
    // workgroup's threads; steps at the stream's start (taps before it are padding); rows so
    // wide that the taps take 5 dispatches (in one, lavapipe would end each invocation part way).
    // A batch of three streams: the first at `newest`, the second not taking the step (its
    // block must stay poisoned), the third 5 inputs later and writing elsewhere in its block.
    assert_eq!(stream::taps_per_dispatch(128), 481);
    assert_eq!(stream::taps_per_dispatch(8192), 7);
    // A software adapter fuses the norm only where the taps and the max over the outputs fit one
    // invocation's budget: at 128 channels and outputs, 480 taps do (16,359 iterations), 481
    // do not (16,393), though 481 taps alone fit one dispatch.
    assert!(stream::conv_norm_fuses(128, 128, 480));
    assert!(!stream::conv_norm_fuses(128, 128, 481));
    assert!(!stream::conv_norm_fuses(128, 129, 9));
    assert!(stream::conv_norm_fuses(128, 128, 9));
    const B: usize = 3;
    for &(cin, cout, k, up, newest, norm) in &[
        (13, 64, 51, 1, 0, true),
        (13, 64, 51, 1, 70, true),
        (96, 130, 5, 2, 3, true),
        (8, 3, 1, 1, 9, false),
        (64, 64, 51, 2, 200, true),
        (8190, 5, 33, 1, 40, false),
    ] {
        for c in families() {
            let family = c.kernels.name();
            let ring_len = stream::ring_slots(k, up) + 1;
            let rings: Vec<Vec<f32>> = (0..B).map(|_| rng.vec(ring_len * cin)).collect();
            let w = rng.vec_scaled(cout * cin * k, 0.2);
            let b = rng.vec(cout);
            let block = 2 * cout + 3;
            let out = c.filled("out", &[B, block], f32::NAN).unwrap();
            let mut rec = Recorder::new(c);
            // The GPU's ring has rows padded to a multiple of 4 (zeros), and the step reads the
            // weights in its own layout, made on the GPU from PyTorch's.
            let row = stream::padded(cin);
            let mut padded_ring = vec![0.0; B * ring_len * row];
            for (s, ring) in rings.iter().enumerate() {
                for (slot, values) in ring.chunks(cin).enumerate() {
                    let at = (s * ring_len + slot) * row;
                    padded_ring[at..at + cin].copy_from_slice(values);
                }
            }
            let (tr, tw, tb) = (
                c.upload("ring", &[B, ring_len, row], &padded_ring).unwrap(),
                c.upload("w", &[cout, cin, k], &w).unwrap(),
                c.upload("b", &[cout], &b).unwrap(),
            );
            let step_w = stream::step_weight(&mut rec, &[(&tw, &tb)], "w_step").unwrap();
            let mut table = stream::StepTable::new(c, "table", (B, 1), 1).unwrap();
            let places = [
                Some(stream::Place::conv(newest, cout + 3)),
                None,
                Some(stream::Place::conv(newest + 5, 0)),
            ];
            stream::conv_step(&mut rec, &mut table, &tr, up, &step_w, norm, &out, &places).unwrap();
            table.upload(c).unwrap();
            let [got, got_w]: [Vec<f32>; 2] =
                read_all(rec, &[&out, &step_w.tensor]).try_into().unwrap();
            assert_close(
                &format!("{family}: step_layout {cout}x{cin}x{k}"),
                &got_w,
                &reference::step_layout(&w, cout, cin, k, row),
                0.0,
            );
            let (first, second, third) = (&got[..block], &got[block..2 * block], &got[2 * block..]);
            assert!(
                first[..cout + 3]
                    .iter()
                    .chain(second)
                    .chain(&third[cout..])
                    .all(|v| v.is_nan()),
                "wrote outside its place, or for a stream that does not take the step"
            );
            for (name, got, ring, newest) in [
                ("first", &first[cout + 3..], &rings[0], newest),
                ("third", &third[..cout], &rings[2], newest + 5),
            ] {
                let want = reference::conv_step(ring, ring_len, cin, &w, &b, k, newest, up, norm);
                assert_close(
                    &format!(
                        "{family}: conv_step {cin}->{cout} k{k} up{up} at {newest}, {name} stream"
                    ),
                    got,
                    &want,
                    TOL,
                );
            }
        }
    }
    // Pooling in a batch of two, the second stream not taking it.
    let pair = rng.vec(2 * 2 * 70);
    let out = poisoned("pooled", &[2, 3 * 70]);
    let mut rec = Recorder::new(ctx());
    let mut table = stream::StepTable::new(ctx(), "table", (2, 1), 1).unwrap();
    let pair_t = upload("pair", &[2, 140], &pair);
    stream::pool_step(
        &mut rec,
        &mut table,
        &pair_t,
        70,
        &out,
        &[Some(stream::Place::pool(70, 0, 140)), None],
    )
    .unwrap();
    table.upload(ctx()).unwrap();
    let got = read_all(rec, &[&out]).remove(0);
    let want: Vec<f32> = (0..70).map(|c| pair[c].max(pair[70 + c])).collect();
    assert!(got[..140].iter().chain(&got[210..]).all(|v| v.is_nan()));
    assert_close("pool_step", &got[140..210], &want, 0.0);
}

#[test]
fn stream_steps_of_an_ensemble_read_each_members_weights() {
    // Three members of three streams: rows member-major (row = member * 3 + stream), the second
    // stream not taking the step, the third at another place, near its start (taps before it
    // are padding). Each taken row is its member's convolution at its stream's place.
    let mut rng = Rng::new(12);
    let (members, streams, cin, cout, k) = (3, 3, 13, 10, 9);
    let ring_len = stream::ring_slots(k, 1);
    let row = stream::padded(cin);
    for c in families() {
        let family = c.kernels.name();
        let rows = members * streams;
        let rings: Vec<Vec<f32>> = (0..rows).map(|_| rng.vec(ring_len * cin)).collect();
        let mut padded_ring = vec![0.0; rows * ring_len * row];
        for (r, ring) in rings.iter().enumerate() {
            for (slot, values) in ring.chunks(cin).enumerate() {
                let at = (r * ring_len + slot) * row;
                padded_ring[at..at + cin].copy_from_slice(values);
            }
        }
        let ws: Vec<(Vec<f32>, Vec<f32>)> = (0..members)
            .map(|_| (rng.vec_scaled(cout * cin * k, 0.2), rng.vec(cout)))
            .collect();
        let tensors: Vec<_> = (ws.iter())
            .map(|(w, b)| {
                (
                    c.upload("w", &[cout, cin, k], w).unwrap(),
                    c.upload("b", &[cout], b).unwrap(),
                )
            })
            .collect();
        let pairs: Vec<_> = tensors.iter().map(|(w, b)| (w, b)).collect();
        let mut rec = Recorder::new(c);
        let step_w = stream::step_weight(&mut rec, &pairs, "w_step").unwrap();
        let ring = c
            .upload("ring", &[rows, ring_len, row], &padded_ring)
            .unwrap();
        let out = c.filled("out", &[rows, cout], f32::NAN).unwrap();
        let mut table = stream::StepTable::new(c, "table", (streams, members), 1).unwrap();
        let newest = [Some(12), None, Some(4)];
        let places = newest.map(|n| n.map(|n| stream::Place::conv(n, 0)));
        stream::conv_step(&mut rec, &mut table, &ring, 1, &step_w, true, &out, &places).unwrap();
        table.upload(c).unwrap();
        let got = read_all(rec, &[&out]).remove(0);
        for (m, (w, b)) in ws.iter().enumerate() {
            for (s, n) in newest.iter().enumerate() {
                let r = m * streams + s;
                let got = &got[r * cout..(r + 1) * cout];
                match n {
                    Some(n) => {
                        let want =
                            reference::conv_step(&rings[r], ring_len, cin, w, b, k, *n, 1, true);
                        let what = format!("{family}: conv_step of member {m}, stream {s}");
                        assert_close(&what, got, &want, TOL);
                    }
                    None => assert!(
                        got.iter().all(|v| v.is_nan()),
                        "{family}: member {m}'s row of a stream that does not take the step was written"
                    ),
                }
            }
        }
    }
}

#[test]
fn stream_lstm_steps_match_reference() {
    // (members, streams, I, H): the arms' LSTM (19 -> 64) of an ensemble of 3 in a batch of
    // 2, the second stream not taking the step (its h and c carried over, its y untouched);
    // a bottleneck LSTM (128 -> 128) of one model; an odd hidden size over several workgroups.
    let mut rng = Rng::new(13);
    for &(members, streams, i, h) in &[(3, 2, 19, 64), (1, 1, 128, 128), (2, 3, 7, 37)] {
        let rows = members * streams;
        let ws: Vec<[Vec<f32>; 4]> = (0..members)
            .map(|_| {
                [
                    rng.vec_scaled(4 * h * i, 0.4),
                    rng.vec_scaled(4 * h * h, 0.3),
                    rng.vec(4 * h),
                    rng.vec(4 * h),
                ]
            })
            .collect();
        let (x, hc) = (rng.vec(rows * i), rng.vec(rows * 2 * h));
        for c in families() {
            let family = c.kernels.name();
            let lws: Vec<LstmWeights> = (ws.iter())
                .map(|w| LstmWeights::upload(c, "lstm", i, h, &w[0], &w[1], &w[2], &w[3]).unwrap())
                .collect();
            let mut rec = Recorder::new(c);
            let step_w =
                lstm_step::step_lstm(&mut rec, &lws.iter().collect::<Vec<_>>(), "w").unwrap();
            let (tx, t_in) = (
                c.upload("x", &[rows, i], &x).unwrap(),
                c.upload("hc_in", &[rows, 2 * h], &hc).unwrap(),
            );
            let t_out = c.filled("hc_out", &[rows, 2 * h], f32::NAN).unwrap();
            let y = c.filled("y", &[rows, h], f32::NAN).unwrap();
            let mut table = stream::StepTable::new(c, "table", (streams, members), 1).unwrap();
            let places: Vec<_> = (0..streams)
                .map(|b| (b != 1).then(stream::Place::default))
                .collect();
            let site = table.step("lstm", &places).unwrap();
            lstm_step::lstm_step(&mut rec, &table, site, &step_w, &tx, &t_in, &t_out, &y).unwrap();
            table.upload(c).unwrap();
            let [got_hc, got_y]: [Vec<f32>; 2] = read_all(rec, &[&t_out, &y]).try_into().unwrap();
            for r in 0..rows {
                let (m, b) = (r / streams, r % streams);
                let (hc_r, got_hc_r) = (
                    &hc[r * 2 * h..(r + 1) * 2 * h],
                    &got_hc[r * 2 * h..(r + 1) * 2 * h],
                );
                let got_y_r = &got_y[r * h..(r + 1) * h];
                let what = format!("{family}: lstm_step I={i} H={h}, member {m} stream {b}");
                if b == 1 {
                    assert_close(&format!("{what} (left) h, c"), got_hc_r, hc_r, 0.0);
                    assert!(
                        got_y_r.iter().all(|v| v.is_nan()),
                        "{what}: y of a row left"
                    );
                    continue;
                }
                let w = &ws[m];
                let (want_y, hn, cn) = reference::lstm(
                    &x[r * i..(r + 1) * i],
                    1,
                    1,
                    i,
                    h,
                    &w[0],
                    &w[1],
                    &w[2],
                    &w[3],
                    Some((&hc_r[..h], &hc_r[h..])),
                );
                assert_close(&format!("{what} y"), got_y_r, &want_y, TOL);
                assert_close(&format!("{what} h"), &got_hc_r[..h], &hn, TOL);
                assert_close(&format!("{what} c"), &got_hc_r[h..], &cn, TOL);
            }
        }
    }
}

#[test]
fn a_ring_too_short_for_its_kernel_is_refused() {
    let mut rec = Recorder::new(ctx());
    let (w, b) = (
        upload("w", &[2, 4, 51], &[0.0; 408]),
        upload("b", &[2], &[0.0; 2]),
    );
    let w = stream::step_weight(&mut rec, &[(&w, &b)], "w").unwrap();
    let mut table = stream::StepTable::new(ctx(), "table", (1, 1), 2).unwrap();
    let at = [Some(stream::Place::conv(0, 0))];
    let e = stream::conv_step(
        &mut rec,
        &mut table,
        &upload("ring", &[1, 25, 4], &[0.0; 100]),
        1,
        &w,
        true,
        &poisoned("out", &[1, 2]),
        &at,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("ring 'ring' of 25 slots is too short for kernel 51"),
        "{e}"
    );
    // A row whose one tap is over what a dispatch may run cannot be split by taps.
    let cin = 65_508;
    let (w, b) = (
        upload("w", &[1, cin, 1], &vec![0.0; cin]),
        upload("b", &[1], &[0.0]),
    );
    let w = stream::step_weight(&mut rec, &[(&w, &b)], "w").unwrap();
    let e = stream::conv_step(
        &mut rec,
        &mut table,
        &upload("ring", &[1, 2, cin], &vec![0.0; 2 * cin]),
        1,
        &w,
        false,
        &poisoned("out", &[1, 1]),
        &at,
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains(
            "over 65508 input channels, one tap: one invocation would run 16385 loop iterations"
        ),
        "{e}"
    );
}

#[test]
fn loops_past_what_a_dispatch_may_run_are_refused_naming_the_size() {
    let mut rec = Recorder::new(ctx());
    let says = |e: mrgnet::Error, what: &str| {
        let e = e.to_string();
        assert!(
            e.contains(what) && e.contains("loop iterations, over the 16384 a dispatch may run"),
            "{e}"
        );
    };
    let wide = upload("x", &[1, 8192, 1], &vec![0.0; 8192]);
    let e = tcn::channel_norm(&mut rec, &wide, &poisoned("y", &[1, 8192, 1])).unwrap_err();
    says(
        e,
        "a channel normalisation over 8192 channels: one invocation would run 16386",
    );
    let long = upload("x", &[1, 1, 16_384], &vec![0.0; 16_384]);
    let e = tcn::max_pool_time(&mut rec, &long, 16_384, 0, &poisoned("y", &[1, 1, 1])).unwrap_err();
    says(e, "a max-pool over time by 16384");
    let plane = upload("x", &[1, 1, 128, 128], &vec![0.0; 128 * 128]);
    let e = pool::global_avg_pool(&mut rec, &plane, &poisoned("y", &[1, 1])).unwrap_err();
    says(e, "an average over a 128x128 plane");
    let e =
        pool::max_pool2d(&mut rec, &plane, 128, 1, 0, &poisoned("y", &[1, 1, 1, 1])).unwrap_err();
    says(
        e,
        "a max-pool window of 128x128: one invocation would run 16641",
    );
    let e = rgcn::rgcn_basis(
        &mut rec,
        &upload("bases", &[16_384, 1, 1], &vec![0.0; 16_384]),
        &upload("coeff", &[1, 16_384], &vec![0.0; 16_384]),
        &poisoned("w", &[1, 1]),
    )
    .unwrap_err();
    says(e, "a weight composed of 16384 bases");
}

#[test]
fn upsample_to_a_length_that_does_not_fit_is_refused() {
    let x = upload("x", &[1, 4, 5], &[0.0; 20]);
    let mut rec = Recorder::new(ctx());
    let err = tcn::upsample_time(&mut rec, &x, 2, &poisoned("y", &[1, 4, 8])).unwrap_err();
    assert!(
        err.to_string()
            .contains("cannot upsample 'x' [1, 4, 5] by 2"),
        "{err}"
    );
}

#[test]
fn average_matches_reference() {
    let mut rng = Rng::new(11);
    for n in [1, 257, 64 * 1001] {
        let (a, b) = (rng.vec(n), rng.vec(n));
        let out = poisoned("avg", &[n]);
        let mut rec = Recorder::new(ctx());
        elementwise::average(
            &mut rec,
            &upload("a", &[n], &a),
            &upload("b", &[n], &b),
            &out,
        )
        .unwrap();
        assert_close(
            &format!("average {n}"),
            &read_all(rec, &[&out])[0],
            &reference::average(&a, &b),
            0.0,
        );
    }
}

#[allow(clippy::type_complexity)]
fn run_lstm(
    c: &'static mrgnet::Context,
    t: usize,
    b: usize,
    i: usize,
    h: usize,
    x: &[f32],
    w: (&[f32], &[f32], &[f32], &[f32]),
) -> Vec<Vec<f32>> {
    let lw = LstmWeights::upload(c, "lstm", i, h, w.0, w.1, w.2, w.3).unwrap();
    let (gates, y, hn, cn) = (
        c.filled("gates", &[t, b, 4 * h], f32::NAN).unwrap(),
        c.filled("y", &[t, b, h], f32::NAN).unwrap(),
        c.filled("hn", &[b, h], f32::NAN).unwrap(),
        c.filled("cn", &[b, h], f32::NAN).unwrap(),
    );
    let mut rec = Recorder::new(c);
    lstm::lstm(
        &mut rec,
        &lw,
        &c.upload("x", &[t, b, i], x).unwrap(),
        &gates,
        &y,
        &hn,
        &cn,
    )
    .unwrap();
    read_all(rec, &[&y, &hn, &cn])
}

#[test]
fn lstm_matches_reference() {
    let mut rng = Rng::new(8);
    // (T, B, I, H): the per-arm LSTM (13 -> 64), T = 1, batch 3, odd H, and
    // T = 1100, which spans several recurrent dispatches (steps_per_dispatch(64) = 227; 102 on
    // the software adapters' main_cpu, for H a multiple of 4), and
    // H = 512 over 200 steps: 8 gate rows a thread, so 3 steps a dispatch (lavapipe stopped
    // invocations short when the chunks were sized for one row a thread).
    for &(t, b, i, h) in &[
        (40, 1, 13, 64),
        (1, 3, 13, 64),
        (25, 3, 7, 5),
        (9, 2, 64, 130),
        (1100, 2, 13, 64),
        (200, 1, 13, 512),
    ] {
        let x = rng.vec(t * b * i);
        // Recurrent weights shrink with H so that wide layers' gates do not all saturate.
        let scale = 0.4 * (64.0 / h as f32).sqrt().min(1.0);
        let (w_ih, w_hh, b_ih, b_hh) = (
            rng.vec_scaled(4 * h * i, 0.4),
            rng.vec_scaled(4 * h * h, scale),
            rng.vec(4 * h),
            rng.vec(4 * h),
        );
        let (y, hn, cn) = reference::lstm(&x, t, b, i, h, &w_ih, &w_hh, &b_ih, &b_hh, None);
        for c in families() {
            let got = run_lstm(c, t, b, i, h, &x, (&w_ih, &w_hh, &b_ih, &b_hh));
            let what = format!("{}: lstm T={t} B={b} I={i} H={h}", c.kernels.name());
            assert_close(&format!("{what} y"), &got[0], &y, TOL);
            assert_close(&format!("{what} h_n"), &got[1], &hn, TOL);
            assert_close(&format!("{what} c_n"), &got[2], &cn, TOL);
        }
    }
}

#[test]
fn lstm_chunks_follow_the_gate_rows_each_thread_runs() {
    use lstm::{iterations_per_step, steps_per_dispatch};
    // One gate row a thread up to H = 64, two at 128 (the bottleneck LSTM), eight at 512.
    assert_eq!(
        [64, 128, 512].map(iterations_per_step),
        [72, 2 * 136, 8 * 520]
    );
    assert_eq!([64, 128, 512].map(steps_per_dispatch), [227, 60, 3]);
    // main_cpu: 8 lanes, 8 units each at H = 64, each a loop over 16 vec4s (and 4 more).
    assert_eq!(lstm::cpu_iterations_per_step(64), 160);
    // A layer whose one step is over the budget is refused before anything is recorded (on an
    // adapter with the workgroup memory to hold its state; on others that is refused first).
    let h = 1100;
    let lw = LstmWeights::upload(
        ctx(),
        "wide",
        1,
        h,
        &vec![0.0; 4 * h],
        &vec![0.0; 4 * h * h],
        &vec![0.0; 4 * h],
        &vec![0.0; 4 * h],
    )
    .unwrap();
    let mut rec = Recorder::new(ctx());
    let e = lstm::lstm(
        &mut rec,
        &lw,
        &upload("x", &[2, 1, 1], &[0.0; 2]),
        &poisoned("gates", &[2, 1, 4 * h]),
        &poisoned("y", &[2, 1, h]),
        &poisoned("hn", &[1, h]),
        &poisoned("cn", &[1, h]),
    )
    .unwrap_err()
    .to_string();
    let fits = 6 * h * 4 <= ctx().limits.max_compute_workgroup_storage_size as usize;
    let want = match fits {
        true => "an LSTM with hidden size 1100, one recurrent step: one invocation would run 19944 loop iterations",
        false => "max_compute_workgroup_storage_size",
    };
    assert!(e.contains(want), "{e}");
}

#[test]
fn lstm_hand_computed_on_gpu() {
    // i = f = o = sigmoid(0) = 0.5, g = tanh(ln(3)/2) = 0.5: c = 0.25, h = 0.5 tanh(0.25).
    // H = 4 takes the software adapters' main_cpu there, H = 1 the tiled kernel everywhere.
    let g_pre = (3.0f32).ln() / 2.0;
    for c in families() {
        for h in [1, 4] {
            let mut w_ih = vec![0.0; 4 * h];
            w_ih[2 * h..3 * h].fill(g_pre);
            let z = vec![0.0; 4 * h];
            let got = run_lstm(
                c,
                1,
                1,
                1,
                h,
                &[1.0],
                (&w_ih, &vec![0.0; 4 * h * h], &z, &z),
            );
            for (c_j, h_j) in got[2].iter().zip(&got[1]) {
                assert!((c_j - 0.25).abs() < 1e-6, "c = {c_j}");
                assert!((h_j - 0.5 * 0.25f32.tanh()).abs() < 1e-6, "h = {h_j}");
            }
        }
    }
}

fn run_rgcn(
    graph: &RelGraph,
    x: &[f32],
    g: usize,
    fin: usize,
    w_all: &[f32],
    fout: usize,
    bias: Option<&[f32]>,
    relu: bool,
) -> Vec<f32> {
    let n = graph.nodes();
    let gb = graph.upload(ctx()).unwrap();
    let tb = bias.map(|b| upload("bias", &[fout], b));
    let msgs = poisoned("msgs", &[g * n, graph.relations() * fout]);
    let out = poisoned("y", &[g, n, fout]);
    let mut rec = Recorder::new(ctx());
    let tw = upload("w_all", &[fin, graph.relations() * fout], w_all);
    rgcn::rgcn_layer(
        &mut rec,
        &gb,
        &upload("x", &[g, n, fin], x),
        &tw,
        tb.as_ref(),
        relu,
        &msgs,
        &out,
    )
    .unwrap();
    read_all(rec, &[&out]).remove(0)
}

#[test]
fn rgcn_matches_reference() {
    let mut rng = Rng::new(9);
    let e = |src, dst, rel| Edge { src, dst, rel };
    // A different graph: 4 nodes, 2 relations, node 3 without in-edges, node 2 with two.
    let other = RelGraph::new(
        4,
        2,
        vec![e(0, 1, 0), e(1, 2, 0), e(3, 2, 0), e(2, 0, 1), e(0, 2, 1)],
    )
    .unwrap();
    for (graph, g, fin, fout, nb) in [
        (RelGraph::mrg_net(), 37, 64, 64, 2),
        (RelGraph::mrg_net(), 1, 13, 7, 3),
        (other, 5, 9, 70, 1),
    ] {
        let (bases, coeff) = (rng.vec(nb * fin * fout), rng.vec(graph.relations() * nb));
        let w_all = reference::rgcn_basis(&bases, &coeff, nb, fin, fout, graph.relations());
        // The basis kernel against its reference.
        let out = poisoned("w_all", &[fin, graph.relations() * fout]);
        let mut rec = Recorder::new(ctx());
        rgcn::rgcn_basis(
            &mut rec,
            &upload("bases", &[nb, fin, fout], &bases),
            &upload("coeff", &[graph.relations(), nb], &coeff),
            &out,
        )
        .unwrap();
        assert_close(
            &format!("rgcn_basis {nb}x{fin}x{fout}"),
            &read_all(rec, &[&out])[0],
            &w_all,
            TOL,
        );
        let x = rng.vec(g * graph.nodes() * fin);
        let bias = rng.vec(fout);
        for relu in [false, true] {
            let want = reference::rgcn_layer(&graph, &x, g, fin, &w_all, fout, Some(&bias), relu);
            let got = run_rgcn(&graph, &x, g, fin, &w_all, fout, Some(&bias), relu);
            assert_close(
                &format!(
                    "rgcn {} nodes, G={g}, {fin}->{fout}, relu={relu}",
                    graph.nodes()
                ),
                &got,
                &want,
                TOL,
            );
        }
    }
}

#[test]
fn rgcn_hand_computed_on_gpu() {
    // Same case as the reference's unit test: W_0 = 2, W_1 = 10, bias 0.5, x = [1, 3, 5].
    let e = |src, dst, rel| Edge { src, dst, rel };
    let graph = RelGraph::new(3, 2, vec![e(0, 2, 0), e(1, 2, 0), e(0, 1, 1)]).unwrap();
    let got = run_rgcn(
        &graph,
        &[1.0, 3.0, 5.0],
        1,
        1,
        &[2.0, 10.0],
        1,
        Some(&[0.5]),
        false,
    );
    assert_eq!(got, vec![0.5, 10.5, 4.5]);
}

#[test]
fn layout_and_head_match_reference() {
    let mut rng = Rng::new(10);
    for &(b, r, c) in &[(1, 1000, 128), (3, 13, 1), (2, 7, 65)] {
        let x = rng.vec(b * r * c);
        let out = poisoned("t", &[b, c, r]);
        let mut rec = Recorder::new(ctx());
        layout::transpose(&mut rec, &upload("x", &[b, r, c], &x), &out).unwrap();
        assert_close(
            &format!("transpose {b}x{r}x{c}"),
            &read_all(rec, &[&out])[0],
            &reference::transpose(&x, b, r, c),
            0.0,
        );
    }
    let rows = 37;
    let (a, bb, c) = (rng.vec(rows * 64), rng.vec(rows * 64), rng.vec(rows * 13));
    let out = poisoned("cat", &[rows, 141]);
    let mut rec = Recorder::new(ctx());
    let parts = [
        upload("a", &[rows, 64], &a),
        upload("b", &[rows, 64], &bb),
        upload("c", &[rows, 13], &c),
    ];
    layout::concat_cols(&mut rec, &[&parts[0], &parts[1], &parts[2]], &out).unwrap();
    let want = reference::concat_cols(&[(&a, 64), (&bb, 64), (&c, 13)], rows);
    assert_close("concat", &read_all(rec, &[&out])[0], &want, 0.0);

    // A gather of rows: repeats, skips, the last row; an index past the input reads the last.
    for &(n, c, ref index) in &[
        (9usize, 10usize, vec![0usize, 0, 2, 3, 5, 8, 8]),
        (1, 3, vec![0]),
        (300, 1, (0..1000).map(|i| i * 299 / 999).collect()),
    ] {
        let x = rng.vec(n * c);
        let out = poisoned("gathered", &[index.len(), c]);
        let idx: Vec<u32> = index.iter().map(|&i| i as u32).collect();
        let mut rec = Recorder::new(ctx());
        layout::gather_rows(
            &mut rec,
            &upload("x", &[n, c], &x),
            &ctx().upload_u32("i", &[idx.len()], &idx).unwrap(),
            &out,
        )
        .unwrap();
        assert_close(
            &format!("gather {n}x{c}"),
            &read_all(rec, &[&out])[0],
            &reference::gather_rows(&x, c, index),
            0.0,
        );
    }
    let out = poisoned("gathered", &[2, 4]);
    let x = rng.vec(12);
    let mut rec = Recorder::new(ctx());
    let index = ctx().upload_u32("i", &[2], &[2, 3]).unwrap();
    layout::gather_rows(&mut rec, &upload("x", &[3, 4], &x), &index, &out).unwrap();
    let want = reference::gather_rows(&x, 4, &[2, 2]);
    assert_close(
        "gather past the input",
        &read_all(rec, &[&out])[0],
        &want,
        0.0,
    );

    for &(rows, c) in &[(1, 1), (1001, 10), (5, 17)] {
        let mut x = rng.vec_scaled(rows * c, 20.0);
        if c > 2 {
            x[1] = x[0].max(x[2]) + 1.0;
            x[2] = x[1]; // a tie: the first maximum must win
        }
        let (want_p, want_l) = reference::softmax_argmax(&x, rows, c);
        let (probs, labels) = (poisoned("p", &[rows, c]), poisoned_u32("l", &[rows]));
        let mut rec = Recorder::new(ctx());
        head::softmax_argmax(&mut rec, &upload("logits", &[rows, c], &x), &probs, &labels).unwrap();
        let mut got = rec.finish_read(&[&probs, &labels]).unwrap();
        let got_l = got.pop().unwrap().into_u32().unwrap();
        let got_p = got.pop().unwrap().into_f32().unwrap();
        assert_close(&format!("softmax {rows}x{c}"), &got_p, &want_p, TOL);
        assert_eq!(got_l, want_l, "argmax {rows}x{c}");
    }

    // Logits 300 apart underflow a member's float32 probabilities to 0: the ensemble's logits
    // must stay finite (assert_close fails on any that is not) and right. 8 members of 1000
    // classes, the most a weights file may hold: a thread per row would run 32 million loop
    // iterations, which lavapipe cuts short.
    for &(rows, k, c, scale) in &[
        (1, 1, 1, 1.0),
        (1001, 3, 10, 20.0),
        (5, 2, 17, 300.0),
        (2, 8, 1000, 20.0),
    ] {
        let x = rng.vec_scaled(rows * k * c, scale);
        let want = reference::ensemble_logits(&x, rows, k, c);
        let out = poisoned("ensemble", &[rows, c]);
        let stats = poisoned("stats", &[rows, 2 * k]);
        let mut rec = Recorder::new(ctx());
        let members = upload("members", &[rows, k * c], &x);
        head::ensemble_logits(&mut rec, &members, k, &stats, &out).unwrap();
        let got = &read_all(rec, &[&out])[0];
        assert_close(
            &format!("ensemble {rows}x{k}x{c}"),
            got,
            &want,
            TOL * scale as f64,
        );
    }
    let mut rec = Recorder::new(ctx());
    let err = head::ensemble_logits(
        &mut rec,
        &upload("members", &[2, 9], &[0.0; 18]),
        2,
        &poisoned("stats", &[2, 4]),
        &poisoned("e", &[2, 4]),
    )
    .unwrap_err();
    assert!(
        err.to_string()
            .contains("9 member columns for 2 members of 4 classes"),
        "{err}"
    );
    // Heads whose invocations would run past what a dispatch may are refused, naming the size.
    assert_eq!(head::softmax_iterations(5461), 16_385);
    let c = 5461;
    let err = head::softmax_argmax(
        &mut rec,
        &upload("logits", &[1, c], &vec![0.0; c]),
        &poisoned("p", &[1, c]),
        &poisoned_u32("l", &[1]),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("a head of 5461 classes: one invocation would run 16385 loop iterations"),
        "{err}"
    );
    let c = 8192;
    let err = head::ensemble_logits(
        &mut rec,
        &upload("members", &[1, 2 * c], &vec![0.0; 2 * c]),
        2,
        &poisoned("stats", &[1, 4]),
        &poisoned("e", &[1, c]),
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("an ensemble's members of 8192 classes: one invocation would run 16385"),
        "{err}"
    );
}

#[test]
fn recorders_on_several_threads_keep_their_own_parameters() {
    // Each recorder's parameters share the context's uniform buffer: one written between
    // another's write and its submit would overwrite them (lengths here differ per thread, so
    // a wrong `n` leaves elements unwritten, NaN).
    std::thread::scope(|s| {
        for th in 0..4usize {
            s.spawn(move || {
                let n = 100 + 37 * th;
                let a: Vec<f32> = (0..n).map(|i| i as f32).collect();
                let b: Vec<f32> = (0..n).map(|i| (th * 1000) as f32 - i as f32).collect();
                let (ta, tb) = (upload("a", &[n], &a), upload("b", &[n], &b));
                for _ in 0..15 {
                    let out = poisoned("out", &[n]);
                    let mut rec = Recorder::new(ctx());
                    elementwise::average(&mut rec, &ta, &tb, &out).unwrap();
                    let got = read_all(rec, &[&out]).remove(0);
                    assert_close(
                        &format!("thread {th}"),
                        &got,
                        &reference::average(&a, &b),
                        0.0,
                    );
                }
            });
        }
    });
}

#[test]
fn read_backs_come_in_each_tensors_element_type() {
    let c = ctx();
    let (f, u) = (
        c.upload("f", &[3], &[1.5, -2.0, 0.25]).unwrap(),
        c.upload_u32("u", &[2], &[7, u32::MAX]).unwrap(),
    );
    let mut back = Recorder::new(c).finish_read(&[&f, &u]).unwrap();
    assert_eq!(back[1], mrgnet::gpu::HostData::U32(vec![7, u32::MAX]));
    let e = back.pop().unwrap().into_f32().unwrap_err().to_string();
    assert!(e.contains("a u32 tensor read as f32"), "{e}");
    assert_eq!(back.pop().unwrap().into_f32().unwrap(), [1.5, -2.0, 0.25]);
}
