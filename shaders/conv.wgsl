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

@group(0) @binding(0) var<uniform> p: Params;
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

// conv1d_cpu: the family for software adapters (src/kernels/mod.rs, `KernelFamily::Cpu`), for
// 1-D convolutions (H = 1, KH = 1): no workgroup memory, no barriers; each invocation computes
// 8 output channels x 8 consecutive positions of one batch row in 16 named vec4 accumulators,
// walking k as (input channel, tap) with counters, so that nothing is divided per element and
// neighbouring positions read neighbouring inputs. An 8 x 8 workgroup covers 64 channels x 64
// positions; the grid's x is batch x the row's blocks of 64 positions.
@compute @workgroup_size(8, 8)
fn conv1d_cpu(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let kdim = p.cin * p.kw;
    let blocks = (p.ow + 63u) / 64u;
    let b = wid.x / blocks;
    let ox0 = (wid.x % blocks) * 64u + lid.x * 8u;
    let co0 = wid.y * 64u + lid.y * 8u;
    if (co0 >= p.cout || ox0 >= p.ow || b >= p.batch) {
        return;
    }
    let lc = p.cout - 1u;
    let w0 = min(co0 + 0u, lc) * kdim;
    let w1 = min(co0 + 1u, lc) * kdim;
    let w2 = min(co0 + 2u, lc) * kdim;
    let w3 = min(co0 + 3u, lc) * kdim;
    let w4 = min(co0 + 4u, lc) * kdim;
    let w5 = min(co0 + 5u, lc) * kdim;
    let w6 = min(co0 + 6u, lc) * kdim;
    let w7 = min(co0 + 7u, lc) * kdim;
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
    let s = i32(p.sw);
    var ci = p.k_begin / p.kw;
    var kx = p.k_begin % p.kw;
    for (var k = p.k_begin; k < p.k_end; k++) {
        let base = (b * p.cin + ci) * p.w;
        let i0 = i32(ox0 * p.sw + kx * p.dw) - i32(p.pw);
        let lo = vec4<f32>(tap(base, i0), tap(base, i0 + s), tap(base, i0 + 2 * s), tap(base, i0 + 3 * s));
        let hi = vec4<f32>(tap(base, i0 + 4 * s), tap(base, i0 + 5 * s), tap(base, i0 + 6 * s), tap(base, i0 + 7 * s));
        let v0 = vec4<f32>(weight[w0 + k]);
        a0l = fma(v0, lo, a0l);
        a0h = fma(v0, hi, a0h);
        let v1 = vec4<f32>(weight[w1 + k]);
        a1l = fma(v1, lo, a1l);
        a1h = fma(v1, hi, a1h);
        let v2 = vec4<f32>(weight[w2 + k]);
        a2l = fma(v2, lo, a2l);
        a2h = fma(v2, hi, a2h);
        let v3 = vec4<f32>(weight[w3 + k]);
        a3l = fma(v3, lo, a3l);
        a3h = fma(v3, hi, a3h);
        let v4 = vec4<f32>(weight[w4 + k]);
        a4l = fma(v4, lo, a4l);
        a4h = fma(v4, hi, a4h);
        let v5 = vec4<f32>(weight[w5 + k]);
        a5l = fma(v5, lo, a5l);
        a5h = fma(v5, hi, a5h);
        let v6 = vec4<f32>(weight[w6 + k]);
        a6l = fma(v6, lo, a6l);
        a6h = fma(v6, hi, a6h);
        let v7 = vec4<f32>(weight[w7 + k]);
        a7l = fma(v7, lo, a7l);
        a7h = fma(v7, hi, a7h);
        kx += 1u;
        if (kx == p.kw) {
            kx = 0u;
            ci += 1u;
        }
    }
    put8(b, co0 + 0u, ox0, a0l, a0h, kdim);
    put8(b, co0 + 1u, ox0, a1l, a1h, kdim);
    put8(b, co0 + 2u, ox0, a2l, a2h, kdim);
    put8(b, co0 + 3u, ox0, a3l, a3h, kdim);
    put8(b, co0 + 4u, ox0, a4l, a4h, kdim);
    put8(b, co0 + 5u, ox0, a5l, a5h, kdim);
    put8(b, co0 + 6u, ox0, a6l, a6h, kdim);
    put8(b, co0 + 7u, ox0, a7l, a7h, kdim);
}

// Input row `base`'s value at position `i`, zero outside it (the padding).
fn tap(base: u32, i: i32) -> f32 {
    if (i >= 0 && i < i32(p.w)) {
        return input[base + u32(i)];
    }
    return 0.0;
}

// Channel `co`'s 8 outputs from position `ox0` of batch row `b`, those inside it.
fn put8(b: u32, co: u32, ox0: u32, lo: vec4<f32>, hi: vec4<f32>, kdim: u32) {
    if (co >= p.cout) {
        return;
    }
    for (var c = 0u; c < 8u; c++) {
        let ox = ox0 + c;
        if (ox < p.ow) {
            let idx = (b * p.cout + co) * p.ow + ox;
            output[idx] = finish(select(hi[c & 3u], lo[c & 3u], c < 4u), idx, co, kdim);
        }
    }
}
