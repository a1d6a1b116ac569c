//! Layouts, the head, recorders on several threads and read-backs.

use super::*;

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
