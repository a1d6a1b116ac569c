// Matrix multiply with fused bias and ReLU: Y[M, N] = X[M, K] * B + bias.
// B is W^T for a PyTorch Linear weight W[N, K] (TRANS_B) or a plain [K, N] matrix.
//
// main: tiled, a TM x TN output tile per workgroup. gemv: one invocation per output, for the
// few-row products of a stream (M up to GEMV_MAX_ROWS in src/kernels/matmul.rs), where a 64-row
// tile would compute 64 rows to keep one (on a software adapter, 4.8 ms for a 1 x 192 x 10 head).
//
// A dispatch sums the part k_begin..k_end of K (src/kernels/matmul.rs splits a long K so that
// no invocation runs past the loop iterations a driver allows): one after the first adds what
// the one before it left in y, and the last adds the bias and applies the ReLU.
//
// Prepended by the Rust wrapper (src/kernels/matmul.rs): TM, TN, TK (tile sizes), WG_X, WG_Y
// (workgroup shape), RM = TM / WG_Y and RN = TN / WG_X (outputs per thread), GEMV_WG, TRANS_B,
// HAS_BIAS, RELU, and `struct Params` (MatmulParams).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read> w: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read_write> y: array<f32>;

// Output `idx` (column n) from this dispatch's partial sum: added to the earlier dispatches'
// sum, then, in the last, the bias and ReLU.
fn finish(partial: f32, idx: u32, n: u32) -> f32 {
    var v = partial;
    if (p.k_begin > 0u) {
        v += y[idx];
    }
    if (p.k_end == p.k) {
        if (HAS_BIAS) {
            v += bias[n];
        }
        if (RELU) {
            v = max(v, 0.0);
        }
    }
    return v;
}

var<workgroup> a_tile: array<f32, TK * TM>; // [k][m]
var<workgroup> b_tile: array<f32, TK * TN>; // [k][n]

@compute @workgroup_size(WG_X, WG_Y)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let row0 = wid.y * TM;
    let col0 = wid.x * TN;
    let tid = lid.y * WG_X + lid.x;
    var acc: array<f32, RM * RN>;
    for (var i = 0u; i < RM * RN; i++) {
        acc[i] = 0.0;
    }
    for (var k0 = p.k_begin; k0 < p.k_end; k0 += TK) {
        // Consecutive threads read consecutive k of one X row.
        for (var i = tid; i < TM * TK; i += WG_X * WG_Y) {
            let m = i / TK;
            let kk = i % TK;
            let gm = row0 + m;
            let gk = k0 + kk;
            var v = 0.0;
            if (gm < p.m && gk < p.k_end) {
                v = x[gm * p.k + gk];
            }
            a_tile[kk * TM + m] = v;
        }
        for (var i = tid; i < TN * TK; i += WG_X * WG_Y) {
            var n: u32;
            var kk: u32;
            if (TRANS_B) {
                n = i / TK;
                kk = i % TK;
            } else {
                kk = i / TN;
                n = i % TN;
            }
            let gn = col0 + n;
            let gk = k0 + kk;
            var v = 0.0;
            if (gn < p.n && gk < p.k_end) {
                if (TRANS_B) {
                    v = w[gn * p.k + gk];
                } else {
                    v = w[gk * p.n + gn];
                }
            }
            b_tile[kk * TN + n] = v;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            var b: array<f32, RN>;
            for (var c = 0u; c < RN; c++) {
                b[c] = b_tile[kk * TN + lid.x + c * WG_X];
            }
            for (var r = 0u; r < RM; r++) {
                let a = a_tile[kk * TM + lid.y + r * WG_Y];
                for (var c = 0u; c < RN; c++) {
                    acc[r * RN + c] = fma(a, b[c], acc[r * RN + c]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var r = 0u; r < RM; r++) {
        let gm = row0 + lid.y + r * WG_Y;
        for (var c = 0u; c < RN; c++) {
            let gn = col0 + lid.x + c * WG_X;
            if (gm < p.m && gn < p.n) {
                y[gm * p.n + gn] = finish(acc[r * RN + c], gm * p.n + gn, gn);
            }
        }
    }
}

@compute @workgroup_size(GEMV_WG)
fn gemv(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * GEMV_WG;
    if (idx >= p.m * p.n) {
        return;
    }
    let m = idx / p.n;
    let n = idx % p.n;
    var acc = 0.0;
    for (var k = p.k_begin; k < p.k_end; k++) {
        var b: f32;
        if (TRANS_B) {
            b = w[n * p.k + k];
        } else {
            b = w[k * p.n + n];
        }
        acc = fma(x[m * p.k + k], b, acc);
    }
    y[idx] = finish(acc, idx, n);
}

// main_cpu: the family for software adapters (src/kernels/mod.rs, `KernelFamily::Cpu`), where a
// workgroup runs as SIMD lanes on one CPU thread, so that a barrier is a switch between
// coroutines and a dynamically indexed private array may live in memory. No workgroup memory,
// no barriers: each invocation computes 8 rows x 8 consecutive columns in 16 named vec4
// accumulators, an 8 x 8 workgroup the same 64 x 64 block of outputs as `main`'s. Rows and
// columns past an edge read the last one's (in bounds) and are not written.
@compute @workgroup_size(8, 8)
fn main_cpu(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let row0 = wid.y * 64u + lid.y * 8u;
    let col0 = wid.x * 64u + lid.x * 8u;
    if (row0 >= p.m || col0 >= p.n) {
        return;
    }
    let lm = p.m - 1u;
    let ln = p.n - 1u;
    let x0 = min(row0 + 0u, lm) * p.k;
    let x1 = min(row0 + 1u, lm) * p.k;
    let x2 = min(row0 + 2u, lm) * p.k;
    let x3 = min(row0 + 3u, lm) * p.k;
    let x4 = min(row0 + 4u, lm) * p.k;
    let x5 = min(row0 + 5u, lm) * p.k;
    let x6 = min(row0 + 6u, lm) * p.k;
    let x7 = min(row0 + 7u, lm) * p.k;
    let c0 = select(min(col0 + 0u, ln), min(col0 + 0u, ln) * p.k, TRANS_B);
    let c1 = select(min(col0 + 1u, ln), min(col0 + 1u, ln) * p.k, TRANS_B);
    let c2 = select(min(col0 + 2u, ln), min(col0 + 2u, ln) * p.k, TRANS_B);
    let c3 = select(min(col0 + 3u, ln), min(col0 + 3u, ln) * p.k, TRANS_B);
    let c4 = select(min(col0 + 4u, ln), min(col0 + 4u, ln) * p.k, TRANS_B);
    let c5 = select(min(col0 + 5u, ln), min(col0 + 5u, ln) * p.k, TRANS_B);
    let c6 = select(min(col0 + 6u, ln), min(col0 + 6u, ln) * p.k, TRANS_B);
    let c7 = select(min(col0 + 7u, ln), min(col0 + 7u, ln) * p.k, TRANS_B);
    var a0l = vec4<f32>(0.0);
    var a0h = vec4<f32>(0.0);
    var a1l = vec4<f32>(0.0);
    var a1h = vec4<f32>(0.0);
    var a2l = vec4<f32>(0.0);
    var a2h = vec4<f32>(0.0);
    var a3l = vec4<f32>(0.0);
    var a3h = vec4<f32>(0.0);
    var a4l = vec4<f32>(0.0);
    var a4h = vec4<f32>(0.0);
    var a5l = vec4<f32>(0.0);
    var a5h = vec4<f32>(0.0);
    var a6l = vec4<f32>(0.0);
    var a6h = vec4<f32>(0.0);
    var a7l = vec4<f32>(0.0);
    var a7h = vec4<f32>(0.0);
    for (var k = p.k_begin; k < p.k_end; k++) {
        var bl: vec4<f32>;
        var bh: vec4<f32>;
        if (TRANS_B) {
            bl = vec4<f32>(w[c0 + k], w[c1 + k], w[c2 + k], w[c3 + k]);
            bh = vec4<f32>(w[c4 + k], w[c5 + k], w[c6 + k], w[c7 + k]);
        } else {
            let kn = k * p.n;
            bl = vec4<f32>(w[kn + c0], w[kn + c1], w[kn + c2], w[kn + c3]);
            bh = vec4<f32>(w[kn + c4], w[kn + c5], w[kn + c6], w[kn + c7]);
        }
        let v0 = vec4<f32>(x[x0 + k]);
        a0l = fma(v0, bl, a0l);
        a0h = fma(v0, bh, a0h);
        let v1 = vec4<f32>(x[x1 + k]);
        a1l = fma(v1, bl, a1l);
        a1h = fma(v1, bh, a1h);
        let v2 = vec4<f32>(x[x2 + k]);
        a2l = fma(v2, bl, a2l);
        a2h = fma(v2, bh, a2h);
        let v3 = vec4<f32>(x[x3 + k]);
        a3l = fma(v3, bl, a3l);
        a3h = fma(v3, bh, a3h);
        let v4 = vec4<f32>(x[x4 + k]);
        a4l = fma(v4, bl, a4l);
        a4h = fma(v4, bh, a4h);
        let v5 = vec4<f32>(x[x5 + k]);
        a5l = fma(v5, bl, a5l);
        a5h = fma(v5, bh, a5h);
        let v6 = vec4<f32>(x[x6 + k]);
        a6l = fma(v6, bl, a6l);
        a6h = fma(v6, bh, a6h);
        let v7 = vec4<f32>(x[x7 + k]);
        a7l = fma(v7, bl, a7l);
        a7h = fma(v7, bh, a7h);
    }
    store8(row0 + 0u, col0, a0l, a0h);
    store8(row0 + 1u, col0, a1l, a1h);
    store8(row0 + 2u, col0, a2l, a2h);
    store8(row0 + 3u, col0, a3l, a3h);
    store8(row0 + 4u, col0, a4l, a4h);
    store8(row0 + 5u, col0, a5l, a5h);
    store8(row0 + 6u, col0, a6l, a6h);
    store8(row0 + 7u, col0, a7l, a7h);
}

// Row `row`'s 8 outputs from column `col0`, those inside the matrix.
fn store8(row: u32, col0: u32, lo: vec4<f32>, hi: vec4<f32>) {
    if (row >= p.m) {
        return;
    }
    for (var c = 0u; c < 8u; c++) {
        let n = col0 + c;
        if (n < p.n) {
            let idx = row * p.n + n;
            y[idx] = finish(select(hi[c & 3u], lo[c & 3u], c < 4u), idx, n);
        }
    }
}
