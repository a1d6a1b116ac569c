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

@group(1) @binding(0) var<uniform> p: Params;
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
// coroutines and every load is paid per lane. No workgroup memory, no barriers: each invocation
// computes 16 rows x 16 consecutive columns in 16 named 4 x 4 blocks (m<rows><columns>, column
// j of a block holding column j), so that per k, 16 loads of X and 16 of B feed 256
// multiply-adds. An 8 x 1 workgroup covers 16 rows x 128 columns: its 8 lanes (one SIMD group of
// a 256-bit adapter) read the same rows of X. On lavapipe, at 256 x 256 x 256, it ran 25 GFLOP/s,
// against 13 for a 2 x 8 or 8 x 2 workgroup of the same blocks, 11-17 for 4 x 2, and 8.4 for
// the 8 x 8 blocks of 8 x 8 outputs this kernel had before. Rows and columns past an edge read
// the last one's (in bounds) and are not written.
@compute @workgroup_size(8, 1)
fn main_cpu(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let row0 = wid.y * 16u + lid.y * 16u;
    let col0 = wid.x * 128u + lid.x * 16u;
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
    let x8 = min(row0 + 8u, lm) * p.k;
    let x9 = min(row0 + 9u, lm) * p.k;
    let x10 = min(row0 + 10u, lm) * p.k;
    let x11 = min(row0 + 11u, lm) * p.k;
    let x12 = min(row0 + 12u, lm) * p.k;
    let x13 = min(row0 + 13u, lm) * p.k;
    let x14 = min(row0 + 14u, lm) * p.k;
    let x15 = min(row0 + 15u, lm) * p.k;
    let c0 = col_base(min(col0 + 0u, ln));
    let c1 = col_base(min(col0 + 1u, ln));
    let c2 = col_base(min(col0 + 2u, ln));
    let c3 = col_base(min(col0 + 3u, ln));
    let c4 = col_base(min(col0 + 4u, ln));
    let c5 = col_base(min(col0 + 5u, ln));
    let c6 = col_base(min(col0 + 6u, ln));
    let c7 = col_base(min(col0 + 7u, ln));
    let c8 = col_base(min(col0 + 8u, ln));
    let c9 = col_base(min(col0 + 9u, ln));
    let c10 = col_base(min(col0 + 10u, ln));
    let c11 = col_base(min(col0 + 11u, ln));
    let c12 = col_base(min(col0 + 12u, ln));
    let c13 = col_base(min(col0 + 13u, ln));
    let c14 = col_base(min(col0 + 14u, ln));
    let c15 = col_base(min(col0 + 15u, ln));
    var m00 = mat4x4<f32>(); var m01 = mat4x4<f32>(); var m02 = mat4x4<f32>(); var m03 = mat4x4<f32>();
    var m10 = mat4x4<f32>(); var m11 = mat4x4<f32>(); var m12 = mat4x4<f32>(); var m13 = mat4x4<f32>();
    var m20 = mat4x4<f32>(); var m21 = mat4x4<f32>(); var m22 = mat4x4<f32>(); var m23 = mat4x4<f32>();
    var m30 = mat4x4<f32>(); var m31 = mat4x4<f32>(); var m32 = mat4x4<f32>(); var m33 = mat4x4<f32>();
    for (var k = p.k_begin; k < p.k_end; k++) {
        let a0 = vec4<f32>(x[x0 + k], x[x1 + k], x[x2 + k], x[x3 + k]);
        let a1 = vec4<f32>(x[x4 + k], x[x5 + k], x[x6 + k], x[x7 + k]);
        let a2 = vec4<f32>(x[x8 + k], x[x9 + k], x[x10 + k], x[x11 + k]);
        let a3 = vec4<f32>(x[x12 + k], x[x13 + k], x[x14 + k], x[x15 + k]);
        let b0 = vec4<f32>(b_at(c0, k), b_at(c1, k), b_at(c2, k), b_at(c3, k));
        let b1 = vec4<f32>(b_at(c4, k), b_at(c5, k), b_at(c6, k), b_at(c7, k));
        let b2 = vec4<f32>(b_at(c8, k), b_at(c9, k), b_at(c10, k), b_at(c11, k));
        let b3 = vec4<f32>(b_at(c12, k), b_at(c13, k), b_at(c14, k), b_at(c15, k));
        m00 = outer_add(m00, a0, b0); m01 = outer_add(m01, a0, b1); m02 = outer_add(m02, a0, b2); m03 = outer_add(m03, a0, b3);
        m10 = outer_add(m10, a1, b0); m11 = outer_add(m11, a1, b1); m12 = outer_add(m12, a1, b2); m13 = outer_add(m13, a1, b3);
        m20 = outer_add(m20, a2, b0); m21 = outer_add(m21, a2, b1); m22 = outer_add(m22, a2, b2); m23 = outer_add(m23, a2, b3);
        m30 = outer_add(m30, a3, b0); m31 = outer_add(m31, a3, b1); m32 = outer_add(m32, a3, b2); m33 = outer_add(m33, a3, b3);
    }
    store4x4(row0, col0, m00); store4x4(row0, col0 + 4u, m01); store4x4(row0, col0 + 8u, m02); store4x4(row0, col0 + 12u, m03);
    store4x4(row0 + 4u, col0, m10); store4x4(row0 + 4u, col0 + 4u, m11); store4x4(row0 + 4u, col0 + 8u, m12); store4x4(row0 + 4u, col0 + 12u, m13);
    store4x4(row0 + 8u, col0, m20); store4x4(row0 + 8u, col0 + 4u, m21); store4x4(row0 + 8u, col0 + 8u, m22); store4x4(row0 + 8u, col0 + 12u, m23);
    store4x4(row0 + 12u, col0, m30); store4x4(row0 + 12u, col0 + 4u, m31); store4x4(row0 + 12u, col0 + 8u, m32); store4x4(row0 + 12u, col0 + 12u, m33);
}

// Where column n of B starts: row n of W (W^T, stride K) or element n of B's first row.
fn col_base(n: u32) -> u32 {
    return select(n, n * p.k, TRANS_B);
}

// B[k, n] for the column starting at `base`.
fn b_at(base: u32, k: u32) -> f32 {
    if (TRANS_B) {
        return w[base + k];
    }
    return w[k * p.n + base];
}

// m + the outer product of rows `a` and columns `b`: column j holds column j.
fn outer_add(m: mat4x4<f32>, a: vec4<f32>, b: vec4<f32>) -> mat4x4<f32> {
    return mat4x4<f32>(fma(a, vec4<f32>(b.x), m[0]), fma(a, vec4<f32>(b.y), m[1]), fma(a, vec4<f32>(b.z), m[2]), fma(a, vec4<f32>(b.w), m[3]));
}

// The block of rows row0.. x columns col0.., those inside the matrix.
fn store4x4(row0: u32, col0: u32, m: mat4x4<f32>) {
    for (var j = 0u; j < 4u; j++) {
        let n = col0 + j;
        for (var r = 0u; r < 4u; r++) {
            let row = row0 + r;
            if (row < p.m && n < p.n) {
                let idx = row * p.n + n;
                y[idx] = finish(m[j][r], idx, n);
            }
        }
    }
}
