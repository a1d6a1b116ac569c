// Convolution as an implicit GEMM (no im2col buffer): for output channel co (GEMM row) and
// output position n = (b, oh, ow) (GEMM column), sum over k = (ci, kh, kw) of
// weight[co, k] * input[b, ci, oh*SH - PH + kh*DH, ow*SW - PW + kw*DW], zero outside.
// Then + bias[co], + residual (same layout as the output), ReLU. NCHW, weights
// [Cout, Cin, KH, KW] as PyTorch stores them. 1-D temporal convolution is the case H = 1;
// causal padding is PW = KW - 1 with the output length given explicitly.
// A dispatch sums the part k_begin..k_end of K (src/kernels/conv.rs splits a long K so that no
// invocation runs past the loop iterations a driver allows): one after the first adds what the
// one before it left in the output, and the last adds the bias and residual and applies ReLU.
//
// Prepended by src/kernels/conv.rs: TM, TN, TK, WG_X, WG_Y, RM, RN, HAS_BIAS, HAS_RESIDUAL, RELU,
// and `struct Params` (ConvParams).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read> weight: array<f32>;
@group(0) @binding(3) var<storage, read> bias: array<f32>;
@group(0) @binding(4) var<storage, read> residual: array<f32>;
@group(0) @binding(5) var<storage, read_write> output: array<f32>;

// Output `idx` (channel co) from this dispatch's partial sum: added to the earlier dispatches'
// sum, then, in the last, the bias, the residual and the ReLU.
fn finish(partial: f32, idx: u32, co: u32, kdim: u32) -> f32 {
    var v = partial;
    if (p.k_begin > 0u) {
        v += output[idx];
    }
    if (p.k_end == kdim) {
        if (HAS_BIAS) {
            v += bias[co];
        }
        if (HAS_RESIDUAL) {
            v += residual[idx];
        }
        if (RELU) {
            v = max(v, 0.0);
        }
    }
    return v;
}

var<workgroup> a_tile: array<f32, TK * TM>; // weights [k][co]
var<workgroup> b_tile: array<f32, TK * TN>; // input patches [k][n]

@compute @workgroup_size(WG_X, WG_Y)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let kdim = p.cin * p.kh * p.kw;
    let khw = p.kh * p.kw;
    let spatial = p.oh * p.ow;
    let ncols = p.batch * spatial;
    let row0 = wid.y * TM;
    let col0 = wid.x * TN;
    let tid = lid.y * WG_X + lid.x;
    var acc: array<f32, RM * RN>;
    for (var i = 0u; i < RM * RN; i++) {
        acc[i] = 0.0;
    }
    for (var k0 = p.k_begin; k0 < p.k_end; k0 += TK) {
        for (var i = tid; i < TM * TK; i += WG_X * WG_Y) {
            let m = i / TK;
            let kk = i % TK;
            let gm = row0 + m;
            let gk = k0 + kk;
            var v = 0.0;
            if (gm < p.cout && gk < p.k_end) {
                v = weight[gm * kdim + gk];
            }
            a_tile[kk * TM + m] = v;
        }
        // Consecutive threads take consecutive output positions: neighbouring input reads.
        for (var i = tid; i < TN * TK; i += WG_X * WG_Y) {
            let kk = i / TN;
            let nn = i % TN;
            let gn = col0 + nn;
            let gk = k0 + kk;
            var v = 0.0;
            if (gn < ncols && gk < p.k_end) {
                let ci = gk / khw;
                let r = gk % khw;
                let ky = r / p.kw;
                let kx = r % p.kw;
                let b = gn / spatial;
                let s = gn % spatial;
                let oy = s / p.ow;
                let ox = s % p.ow;
                let iy = i32(oy * p.sh + ky * p.dh) - i32(p.ph);
                let ix = i32(ox * p.sw + kx * p.dw) - i32(p.pw);
                if (iy >= 0 && iy < i32(p.h) && ix >= 0 && ix < i32(p.w)) {
                    v = input[((b * p.cin + ci) * p.h + u32(iy)) * p.w + u32(ix)];
                }
            }
            b_tile[kk * TN + nn] = v;
        }
        workgroupBarrier();
        for (var kk = 0u; kk < TK; kk++) {
            var bv: array<f32, RN>;
            for (var c = 0u; c < RN; c++) {
                bv[c] = b_tile[kk * TN + lid.x + c * WG_X];
            }
            for (var r = 0u; r < RM; r++) {
                let a = a_tile[kk * TM + lid.y + r * WG_Y];
                for (var c = 0u; c < RN; c++) {
                    acc[r * RN + c] = fma(a, bv[c], acc[r * RN + c]);
                }
            }
        }
        workgroupBarrier();
    }
    for (var r = 0u; r < RM; r++) {
        let co = row0 + lid.y + r * WG_Y;
        for (var c = 0u; c < RN; c++) {
            let gn = col0 + lid.x + c * WG_X;
            if (co < p.cout && gn < ncols) {
                let b = gn / spatial;
                let s = gn % spatial;
                let idx = (b * p.cout + co) * spatial + s;
                output[idx] = finish(acc[r * RN + c], idx, co, kdim);
            }
        }
    }
}

// conv_cpu: the family for software adapters (src/kernels/mod.rs, `KernelFamily::Cpu`): no
// workgroup memory, no barriers. A software adapter runs each invocation as one SIMD lane and
// pays for every load per lane, so each invocation computes 16 output channels x 16 consecutive
// positions of one output row, in 16 named 4 x 4 blocks (m<channels><positions>): per k, 16
// weights and 16 inputs feed 256 multiply-adds. k walks (input channel, kernel row, tap) with
// counters, so nothing is divided per element; inside the input row the 16 inputs are read
// without the padding checks. On lavapipe the 1-D case ran 1.4-1.6x an 8 x 8 block (whose 16
// loads fed 64 multiply-adds), and 8 x 16 or 16 x 8 between the two. A 2 x 8 workgroup covers
// 32 channels x 128 positions; the grid's x is the output rows (batch x OH) x each row's blocks.
@compute @workgroup_size(8, 2)
fn conv_cpu(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let kdim = p.cin * p.kh * p.kw;
    let blocks = (p.ow + 127u) / 128u;
    let row = wid.x / blocks;
    let b = row / p.oh;
    let oy = row % p.oh;
    let ox0 = (wid.x % blocks) * 128u + lid.x * 16u;
    let co0 = wid.y * 32u + lid.y * 16u;
    if (co0 >= p.cout || ox0 >= p.ow || b >= p.batch) {
        return;
    }
    // Rows past the last channel read the last one's weights; their outputs are not stored.
    let lc = p.cout - 1u;
    let w0 = min(co0 + 0u, lc) * kdim;
    let w1 = min(co0 + 1u, lc) * kdim;
    let w2 = min(co0 + 2u, lc) * kdim;
    let w3 = min(co0 + 3u, lc) * kdim;
    let w4 = min(co0 + 4u, lc) * kdim;
    let w5 = min(co0 + 5u, lc) * kdim;
    let w6 = min(co0 + 6u, lc) * kdim;
    let w7 = min(co0 + 7u, lc) * kdim;
    let w8 = min(co0 + 8u, lc) * kdim;
    let w9 = min(co0 + 9u, lc) * kdim;
    let w10 = min(co0 + 10u, lc) * kdim;
    let w11 = min(co0 + 11u, lc) * kdim;
    let w12 = min(co0 + 12u, lc) * kdim;
    let w13 = min(co0 + 13u, lc) * kdim;
    let w14 = min(co0 + 14u, lc) * kdim;
    let w15 = min(co0 + 15u, lc) * kdim;
    var m00 = mat4x4<f32>(); var m01 = mat4x4<f32>(); var m02 = mat4x4<f32>(); var m03 = mat4x4<f32>();
    var m10 = mat4x4<f32>(); var m11 = mat4x4<f32>(); var m12 = mat4x4<f32>(); var m13 = mat4x4<f32>();
    var m20 = mat4x4<f32>(); var m21 = mat4x4<f32>(); var m22 = mat4x4<f32>(); var m23 = mat4x4<f32>();
    var m30 = mat4x4<f32>(); var m31 = mat4x4<f32>(); var m32 = mat4x4<f32>(); var m33 = mat4x4<f32>();
    let s = i32(p.sw);
    let khw = p.kh * p.kw;
    var ci = p.k_begin / khw;
    var ky = (p.k_begin % khw) / p.kw;
    var kx = p.k_begin % p.kw;
    for (var k = p.k_begin; k < p.k_end; k++) {
        let iy = i32(oy * p.sh + ky * p.dh) - i32(p.ph);
        let base = ((b * p.cin + ci) * p.h + u32(max(iy, 0))) * p.w;
        let i0 = i32(ox0 * p.sw + kx * p.dw) - i32(p.pw);
        var x0 = vec4<f32>(0.0);
        var x1 = vec4<f32>(0.0);
        var x2 = vec4<f32>(0.0);
        var x3 = vec4<f32>(0.0);
        if (iy < 0 || iy >= i32(p.h)) {
            // A padding row: its inputs stay zero.
        } else if (i0 >= 0 && i0 + 15 * s < i32(p.w)) {
            let u = base + u32(i0);
            let us = p.sw;
            x0 = vec4<f32>(input[u], input[u + us], input[u + 2u * us], input[u + 3u * us]);
            x1 = vec4<f32>(input[u + 4u * us], input[u + 5u * us], input[u + 6u * us], input[u + 7u * us]);
            x2 = vec4<f32>(input[u + 8u * us], input[u + 9u * us], input[u + 10u * us], input[u + 11u * us]);
            x3 = vec4<f32>(input[u + 12u * us], input[u + 13u * us], input[u + 14u * us], input[u + 15u * us]);
        } else {
            x0 = vec4<f32>(tap(base, i0), tap(base, i0 + s), tap(base, i0 + 2 * s), tap(base, i0 + 3 * s));
            x1 = vec4<f32>(tap(base, i0 + 4 * s), tap(base, i0 + 5 * s), tap(base, i0 + 6 * s), tap(base, i0 + 7 * s));
            x2 = vec4<f32>(tap(base, i0 + 8 * s), tap(base, i0 + 9 * s), tap(base, i0 + 10 * s), tap(base, i0 + 11 * s));
            x3 = vec4<f32>(tap(base, i0 + 12 * s), tap(base, i0 + 13 * s), tap(base, i0 + 14 * s), tap(base, i0 + 15 * s));
        }
        let v0 = vec4<f32>(weight[w0 + k], weight[w1 + k], weight[w2 + k], weight[w3 + k]);
        let v1 = vec4<f32>(weight[w4 + k], weight[w5 + k], weight[w6 + k], weight[w7 + k]);
        let v2 = vec4<f32>(weight[w8 + k], weight[w9 + k], weight[w10 + k], weight[w11 + k]);
        let v3 = vec4<f32>(weight[w12 + k], weight[w13 + k], weight[w14 + k], weight[w15 + k]);
        m00 = outer_add(m00, v0, x0); m01 = outer_add(m01, v0, x1); m02 = outer_add(m02, v0, x2); m03 = outer_add(m03, v0, x3);
        m10 = outer_add(m10, v1, x0); m11 = outer_add(m11, v1, x1); m12 = outer_add(m12, v1, x2); m13 = outer_add(m13, v1, x3);
        m20 = outer_add(m20, v2, x0); m21 = outer_add(m21, v2, x1); m22 = outer_add(m22, v2, x2); m23 = outer_add(m23, v2, x3);
        m30 = outer_add(m30, v3, x0); m31 = outer_add(m31, v3, x1); m32 = outer_add(m32, v3, x2); m33 = outer_add(m33, v3, x3);
        kx += 1u;
        if (kx == p.kw) {
            kx = 0u;
            ky += 1u;
            if (ky == p.kh) {
                ky = 0u;
                ci += 1u;
            }
        }
    }
    let o = b * p.oh + oy;
    put4x4(o, co0, ox0, m00); put4x4(o, co0, ox0 + 4u, m01); put4x4(o, co0, ox0 + 8u, m02); put4x4(o, co0, ox0 + 12u, m03);
    put4x4(o, co0 + 4u, ox0, m10); put4x4(o, co0 + 4u, ox0 + 4u, m11); put4x4(o, co0 + 4u, ox0 + 8u, m12); put4x4(o, co0 + 4u, ox0 + 12u, m13);
    put4x4(o, co0 + 8u, ox0, m20); put4x4(o, co0 + 8u, ox0 + 4u, m21); put4x4(o, co0 + 8u, ox0 + 8u, m22); put4x4(o, co0 + 8u, ox0 + 12u, m23);
    put4x4(o, co0 + 12u, ox0, m30); put4x4(o, co0 + 12u, ox0 + 4u, m31); put4x4(o, co0 + 12u, ox0 + 8u, m32); put4x4(o, co0 + 12u, ox0 + 12u, m33);
}

// m + the outer product of channels `v` and positions `x`: column j holds position j.
fn outer_add(m: mat4x4<f32>, v: vec4<f32>, x: vec4<f32>) -> mat4x4<f32> {
    return mat4x4<f32>(fma(v, vec4<f32>(x.x), m[0]), fma(v, vec4<f32>(x.y), m[1]), fma(v, vec4<f32>(x.z), m[2]), fma(v, vec4<f32>(x.w), m[3]));
}

// Input row `base`'s value at position `i`, zero outside it (the padding).
fn tap(base: u32, i: i32) -> f32 {
    if (i >= 0 && i < i32(p.w)) {
        return input[base + u32(i)];
    }
    return 0.0;
}

// The block of channels co0.. x positions ox0.. of output row `o` (batch x OH + oy), those
// inside the output.
fn put4x4(o: u32, co0: u32, ox0: u32, m: mat4x4<f32>) {
    let kdim = p.cin * p.kh * p.kw;
    let b = o / p.oh;
    let oy = o % p.oh;
    for (var j = 0u; j < 4u; j++) {
        let ox = ox0 + j;
        for (var r = 0u; r < 4u; r++) {
            let co = co0 + r;
            if (co < p.cout && ox < p.ow) {
                let idx = ((b * p.cout + co) * p.oh + oy) * p.ow + ox;
                output[idx] = finish(m[j][r], idx, co, kdim);
            }
        }
    }
}
