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
                var v = acc[r * RN + c];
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
                output[idx] = v;
            }
        }
    }
}
