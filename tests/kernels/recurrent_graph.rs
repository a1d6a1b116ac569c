//! The LSTM and the relational graph layers against their CPU references and hand-computed values.

use super::*;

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
