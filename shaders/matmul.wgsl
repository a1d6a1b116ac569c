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
