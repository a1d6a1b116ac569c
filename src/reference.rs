//! Plain CPU versions of every kernel: loops that read like the definitions, f64 accumulation.
//! They are the ground truth the GPU kernels are tested against, and a slow reference backend.

use crate::kernels::conv::ConvGeometry;
use crate::kernels::rgcn::RelGraph;

/// `y[M, N] = x[M, K] B (+ bias) (ReLU)`, `B = W^T` for `w [N, K]` when `trans_b`, else `w [K, N]`.
pub fn matmul(
    x: &[f32],
    m: usize,
    k: usize,
    w: &[f32],
    n: usize,
    trans_b: bool,
    bias: Option<&[f32]>,
    relu: bool,
) -> Vec<f32> {
    let mut y = vec![0.0; m * n];
    for i in 0..m {
        for j in 0..n {
            let mut acc = bias.map_or(0.0, |b| b[j] as f64);
            for kk in 0..k {
                let b = if trans_b {
                    w[j * k + kk]
                } else {
                    w[kk * n + j]
                };
                acc += x[i * k + kk] as f64 * b as f64;
            }
            y[i * n + j] = if relu { acc.max(0.0) } else { acc } as f32;
        }
    }
    y
}

/// Convolution with the geometry's padding, stride and dilation; then bias, residual, ReLU.
pub fn conv(
    g: &ConvGeometry,
    input: &[f32],
    weight: &[f32],
    bias: Option<&[f32]>,
    residual: Option<&[f32]>,
    relu: bool,
) -> Vec<f32> {
    let [oh, ow] = g.out;
    let mut out = vec![0.0; g.batch * g.cout * oh * ow];
    for b in 0..g.batch {
        for co in 0..g.cout {
            for oy in 0..oh {
                for ox in 0..ow {
                    let mut acc = bias.map_or(0.0, |v| v[co] as f64);
                    for ci in 0..g.cin {
                        for ky in 0..g.kh {
                            let iy = (oy * g.stride[0] + ky * g.dilation[0]) as isize
                                - g.pad[0] as isize;
                            if iy < 0 || iy >= g.h as isize {
                                continue;
                            }
                            for kx in 0..g.kw {
                                let ix = (ox * g.stride[1] + kx * g.dilation[1]) as isize
                                    - g.pad[1] as isize;
                                if ix < 0 || ix >= g.w as isize {
                                    continue;
                                }
                                let xv = input
                                    [((b * g.cin + ci) * g.h + iy as usize) * g.w + ix as usize];
                                let wv = weight[((co * g.cin + ci) * g.kh + ky) * g.kw + kx];
                                acc += xv as f64 * wv as f64;
                            }
                        }
                    }
                    let idx = ((b * g.cout + co) * oh + oy) * ow + ox;
                    if let Some(r) = residual {
                        acc += r[idx] as f64;
                    }
                    out[idx] = if relu { acc.max(0.0) } else { acc } as f32;
                }
            }
        }
    }
    out
}

/// Max-pool on `[planes, H, W]` (planes = B * C) with window k, stride s, padding `pad`.
pub fn max_pool2d(
    input: &[f32],
    planes: usize,
    h: usize,
    w: usize,
    k: usize,
    s: usize,
    pad: usize,
) -> Vec<f32> {
    let oh = (h + 2 * pad - k) / s + 1;
    let ow = (w + 2 * pad - k) / s + 1;
    let mut out = vec![f32::NEG_INFINITY; planes * oh * ow];
    for p in 0..planes {
        for oy in 0..oh {
            for ox in 0..ow {
                let o = &mut out[(p * oh + oy) * ow + ox];
                for ky in 0..k {
                    for kx in 0..k {
                        let (iy, ix) = (
                            (oy * s + ky) as isize - pad as isize,
                            (ox * s + kx) as isize - pad as isize,
                        );
                        if iy >= 0 && ix >= 0 && (iy as usize) < h && (ix as usize) < w {
                            *o = o.max(input[(p * h + iy as usize) * w + ix as usize]);
                        }
                    }
                }
            }
        }
    }
    out
}

/// Mean of each `[H * W]` plane.
pub fn global_avg_pool(input: &[f32], planes: usize, hw: usize) -> Vec<f32> {
    (0..planes)
        .map(|p| {
            (input[p * hw..(p + 1) * hw]
                .iter()
                .map(|&v| v as f64)
                .sum::<f64>()
                / hw as f64) as f32
        })
        .collect()
}

/// Lea's channel normalisation on `[B, C, T]`.
pub fn channel_norm(x: &[f32], b: usize, c: usize, t: usize) -> Vec<f32> {
    let mut y = vec![0.0; x.len()];
    for bb in 0..b {
        for tt in 0..t {
            let at = |ch: usize| (bb * c + ch) * t + tt;
            let m = (0..c).map(|ch| x[at(ch)].max(0.0)).fold(0.0f32, f32::max);
            for ch in 0..c {
                y[at(ch)] = x[at(ch)].max(0.0) / (m + 1e-5);
            }
        }
    }
    y
}

/// Max over windows of `factor` steps on `[rows, T]`, ceil(T / factor) outputs per row; window
/// i starts at `i * factor - shift`, clipped to the row (the first or last may be partial).
pub fn max_pool_time(x: &[f32], rows: usize, t: usize, factor: usize, shift: usize) -> Vec<f32> {
    let to = t.div_ceil(factor);
    let mut y = Vec::with_capacity(rows * to);
    for r in 0..rows {
        for i in 0..to {
            let (start, end) = (
                (i * factor).saturating_sub(shift),
                ((i + 1) * factor - shift).min(t),
            );
            let window = &x[r * t + start..r * t + end];
            y.push(window.iter().copied().fold(f32::NEG_INFINITY, f32::max));
        }
    }
    y
}

/// One output of a causal temporal convolution read from a ring of its source stream:
/// `ring [ring_len, cin]` holds source index i at slot `i % ring_len`, the convolution's input
/// at j is source `j / up`, taps before index 0 are zero; channel-normalised if `norm`.
#[allow(clippy::too_many_arguments)]
pub fn conv_step(
    ring: &[f32],
    ring_len: usize,
    cin: usize,
    weight: &[f32],
    bias: &[f32],
    k: usize,
    newest: usize,
    up: usize,
    norm: bool,
) -> Vec<f32> {
    let cout = bias.len();
    let mut y: Vec<f32> = (0..cout)
        .map(|o| {
            let mut acc = bias[o] as f64;
            for tap in 0..k {
                let Some(j) = (newest + tap + 1).checked_sub(k) else {
                    continue;
                };
                let row = (j / up) % ring_len * cin;
                for i in 0..cin {
                    acc += weight[(o * cin + i) * k + tap] as f64 * ring[row + i] as f64;
                }
            }
            acc as f32
        })
        .collect();
    if norm {
        y = channel_norm(&y, 1, cout, 1);
    }
    y
}

/// A convolution's `weight [cout, cin, k]` as a stream step reads it: `[cout, k, cin_padded]`,
/// the channels past `cin` zero.
pub fn step_layout(
    weight: &[f32],
    cout: usize,
    cin: usize,
    k: usize,
    cin_padded: usize,
) -> Vec<f32> {
    let mut y = vec![0.0; cout * k * cin_padded];
    for o in 0..cout {
        for i in 0..cin {
            for tap in 0..k {
                y[(o * k + tap) * cin_padded + i] = weight[(o * cin + i) * k + tap];
            }
        }
    }
    y
}

/// `[rows, T]` -> `[rows, t_out]`, output step i = input step i / factor.
pub fn upsample_time(x: &[f32], rows: usize, t: usize, factor: usize, t_out: usize) -> Vec<f32> {
    let mut y = Vec::with_capacity(rows * t_out);
    for r in 0..rows {
        for i in 0..t_out {
            y.push(x[r * t + i / factor]);
        }
    }
    y
}

/// `(a + b) / 2` element-wise.
pub fn average(a: &[f32], b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(x, y)| (x + y) / 2.0).collect()
}

fn sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + (-x).exp())
}

/// A PyTorch LSTM layer on `x [T, B, I]`, gates (i, f, g, o), from `(h0, c0)` or zeros.
/// Returns `(y [T, B, H], h_n [B, H], c_n [B, H])`.
pub fn lstm(
    x: &[f32],
    t: usize,
    b: usize,
    i: usize,
    h: usize,
    w_ih: &[f32],
    w_hh: &[f32],
    b_ih: &[f32],
    b_hh: &[f32],
    init: Option<(&[f32], &[f32])>,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let (mut hs, mut cs): (Vec<f64>, Vec<f64>) = match init {
        Some((h0, c0)) => (
            h0.iter().map(|&v| v as f64).collect(),
            c0.iter().map(|&v| v as f64).collect(),
        ),
        None => (vec![0.0; b * h], vec![0.0; b * h]),
    };
    let mut y = vec![0.0; t * b * h];
    for step in 0..t {
        for bb in 0..b {
            let xin = &x[(step * b + bb) * i..(step * b + bb + 1) * i];
            let hprev = hs[bb * h..(bb + 1) * h].to_vec();
            let gate = |r: usize| -> f64 {
                let mut acc = b_ih[r] as f64 + b_hh[r] as f64;
                for k in 0..i {
                    acc += w_ih[r * i + k] as f64 * xin[k] as f64;
                }
                for k in 0..h {
                    acc += w_hh[r * h + k] as f64 * hprev[k];
                }
                acc
            };
            for j in 0..h {
                let ig = sigmoid(gate(j));
                let fg = sigmoid(gate(h + j));
                let gg = gate(2 * h + j).tanh();
                let og = sigmoid(gate(3 * h + j));
                let c = fg * cs[bb * h + j] + ig * gg;
                cs[bb * h + j] = c;
                hs[bb * h + j] = og * c.tanh();
                y[(step * b + bb) * h + j] = hs[bb * h + j] as f32;
            }
        }
    }
    let f = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect();
    (y, f(hs), f(cs))
}

/// `W_r = sum_b coeff[r, b] bases[b]`, returned as `[F_in, R * F_out]` (relation-major columns).
pub fn rgcn_basis(
    bases: &[f32],
    coeff: &[f32],
    nb: usize,
    fin: usize,
    fout: usize,
    rels: usize,
) -> Vec<f32> {
    let mut w = vec![0.0; fin * rels * fout];
    for k in 0..fin {
        for r in 0..rels {
            for o in 0..fout {
                let acc: f64 = (0..nb)
                    .map(|b| coeff[r * nb + b] as f64 * bases[(b * fin + k) * fout + o] as f64)
                    .sum();
                w[k * rels * fout + r * fout + o] = acc as f32;
            }
        }
    }
    w
}

/// One R-GCN layer on `x [G, N, F_in]`, straight from the definition:
/// `out_i = bias + sum_r sum_{j in N_i^r} (1 / |N_i^r|) h_j W_r`, then ReLU; no self-loop.
pub fn rgcn_layer(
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
    let rf = graph.relations() * fout;
    let mut out = vec![0.0; g * n * fout];
    for gg in 0..g {
        for i in 0..n {
            for o in 0..fout {
                let mut acc = bias.map_or(0.0, |b| b[o] as f64);
                for r in 0..graph.relations() {
                    let nbrs: Vec<usize> = graph
                        .edges()
                        .iter()
                        .filter(|e| e.dst == i && e.rel == r)
                        .map(|e| e.src)
                        .collect();
                    for &j in &nbrs {
                        let msg: f64 = (0..fin)
                            .map(|k| {
                                x[(gg * n + j) * fin + k] as f64
                                    * w_all[k * rf + r * fout + o] as f64
                            })
                            .sum();
                        acc += msg / nbrs.len() as f64;
                    }
                }
                out[(gg * n + i) * fout + o] = if relu { acc.max(0.0) } else { acc } as f32;
            }
        }
    }
    out
}

/// `[B, R, C]` -> `[B, C, R]`.
pub fn transpose(x: &[f32], b: usize, r: usize, c: usize) -> Vec<f32> {
    let mut y = vec![0.0; x.len()];
    for bb in 0..b {
        for i in 0..r {
            for j in 0..c {
                y[(bb * c + j) * r + i] = x[(bb * r + i) * c + j];
            }
        }
    }
    y
}

/// Concatenate `[rows, C_i]` matrices along columns.
pub fn concat_cols(parts: &[(&[f32], usize)], rows: usize) -> Vec<f32> {
    let mut y = Vec::new();
    for r in 0..rows {
        for (data, c) in parts {
            y.extend_from_slice(&data[r * c..(r + 1) * c]);
        }
    }
    y
}

/// Rows `index` of `x [N, cols]`, in that order.
pub fn gather_rows(x: &[f32], cols: usize, index: &[usize]) -> Vec<f32> {
    index
        .iter()
        .flat_map(|&i| &x[i * cols..(i + 1) * cols])
        .copied()
        .collect()
}

/// An ensemble's logits `[rows, C]` from its `k` members' side by side, `[rows, k * C]`: the
/// log of the members' mean softmax.
pub fn ensemble_logits(x: &[f32], rows: usize, k: usize, c: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * c);
    for r in 0..rows {
        let mut mean = vec![0.0f64; c];
        for m in 0..k {
            let row = &x[(r * k + m) * c..(r * k + m + 1) * c];
            let top = row.iter().fold(f64::NEG_INFINITY, |a, &v| a.max(v as f64));
            let sum: f64 = row.iter().map(|&v| (v as f64 - top).exp()).sum();
            for (acc, &v) in mean.iter_mut().zip(row) {
                *acc += (v as f64 - top).exp() / sum / k as f64;
            }
        }
        out.extend(mean.iter().map(|&p| p.ln() as f32));
    }
    out
}

/// Row softmax and first-maximum argmax of `[rows, C]`.
pub fn softmax_argmax(x: &[f32], rows: usize, c: usize) -> (Vec<f32>, Vec<u32>) {
    let mut probs = Vec::with_capacity(x.len());
    let mut labels = Vec::with_capacity(rows);
    for r in 0..rows {
        let row = &x[r * c..(r + 1) * c];
        let mut best = 0;
        for (j, &v) in row.iter().enumerate() {
            if v > row[best] {
                best = j;
            }
        }
        labels.push(best as u32);
        let m = row[best] as f64;
        let sum: f64 = row.iter().map(|&v| (v as f64 - m).exp()).sum();
        probs.extend(row.iter().map(|&v| ((v as f64 - m).exp() / sum) as f32));
    }
    (probs, labels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::rgcn::{Edge, RelGraph};

    // Hand-computed: I = H = 1, weights chosen so the gates are round numbers.
    // Step 1 from zeros, x = 1: every gate pre-activation is w_ih * 1 + biases.
    //   i = sigmoid(0) = 0.5, f = sigmoid(0) = 0.5, g = tanh(ln 3 / 2) = 0.5, o = sigmoid(0) = 0.5
    //   c1 = 0.5 * 0 + 0.5 * 0.5 = 0.25, h1 = 0.5 * tanh(0.25)
    #[test]
    fn max_pool_time_windows_by_hand() {
        let x = [1.0, 5.0, 2.0, 3.0, 4.0];
        assert_eq!(max_pool_time(&x, 1, 5, 2, 0), vec![5.0, 3.0, 4.0]);
        // Shifted by one: (-, 0), (1, 2), (3, 4).
        assert_eq!(max_pool_time(&x, 1, 5, 2, 1), vec![1.0, 5.0, 4.0]);
    }

    #[test]
    fn lstm_hand_computed_step() {
        let g_pre = (3.0f64).ln() / 2.0; // tanh(ln(3)/2) = 0.5
        let w_ih = [0.0, 0.0, g_pre as f32, 0.0];
        let w_hh = [0.0; 4];
        let zeros = [0.0; 4];
        let (y, h, c) = lstm(&[1.0], 1, 1, 1, 1, &w_ih, &w_hh, &zeros, &zeros, None);
        assert!((c[0] - 0.25).abs() < 1e-7, "c = {}", c[0]);
        let want_h = 0.5 * 0.25f64.tanh();
        assert!((h[0] as f64 - want_h).abs() < 1e-7 && y[0] == h[0]);
    }

    // Hand-computed second step with a recurrent weight and a given initial state.
    // x = [0], h0 = 1, c0 = 2, w_hh = [0, 0, 0, 0] except forget row = 100 (f -> 1), input
    // gate row = -100 (i -> 0): c stays 2, h = sigmoid(0) * tanh(2).
    #[test]
    fn lstm_hand_computed_initial_state() {
        let w_ih = [0.0; 4];
        let w_hh = [-100.0, 100.0, 0.0, 0.0];
        let zeros = [0.0; 4];
        let (_, h, c) = lstm(
            &[0.0],
            1,
            1,
            1,
            1,
            &w_ih,
            &w_hh,
            &zeros,
            &zeros,
            Some((&[1.0], &[2.0])),
        );
        assert!((c[0] - 2.0).abs() < 1e-6);
        assert!((h[0] as f64 - 0.5 * 2.0f64.tanh()).abs() < 1e-6);
    }

    // 3 nodes, 2 relations, F_in = F_out = 1, W_0 = 2, W_1 = 10, bias 0.5.
    // Edges: 0 -r0-> 2, 1 -r0-> 2, 0 -r1-> 1. x = [1, 3, 5].
    //   node 0: no in-edges -> bias 0.5
    //   node 1: r1 from node 0: 10 * 1 / 1 + 0.5 = 10.5
    //   node 2: r0 from 0 and 1, c = 1/2: 2 * (1 + 3) / 2 + 0.5 = 4.5
    #[test]
    fn rgcn_hand_computed() {
        let e = |src, dst, rel| Edge { src, dst, rel };
        let g = RelGraph::new(3, 2, vec![e(0, 2, 0), e(1, 2, 0), e(0, 1, 1)]).unwrap();
        let w_all = [2.0, 10.0];
        let out = rgcn_layer(&g, &[1.0, 3.0, 5.0], 1, 1, &w_all, 1, Some(&[0.5]), false);
        assert_eq!(out, vec![0.5, 10.5, 4.5]);
        // Basis decomposition: two bases 1 and 2, coefficients making W_0 = 2, W_1 = 10.
        let w = rgcn_basis(&[1.0, 2.0], &[0.0, 1.0, 2.0, 4.0], 2, 1, 1, 2);
        assert_eq!(w, vec![2.0, 10.0]);
    }
}
