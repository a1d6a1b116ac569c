//! Linear, matmul, convolutions, pools, the ED-TCN's ops, upsampling and the average against their CPU references.

use super::*;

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
