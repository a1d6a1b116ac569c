//! The stream's step kernels (convolution, norm, pool, LSTM) against their CPU references, and the sizes they refuse.

use super::*;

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
