// The recurrent part of an LSTM layer: one workgroup per batch element walks a chunk of steps
// [t0, t0 + steps), keeping h and c in workgroup memory. Long sequences are split into chunks
// (one dispatch each, see src/kernels/lstm.rs): a chunk starts from the state the previous one
// left, h from y[t0 - 1] and c from c_n. The input projection
// gx[t, b, :] = x[t, b, :] W_ih^T + b_ih + b_hh is computed before, for all steps at once, by
// the matmul kernel. Gate order is PyTorch's: i, f, g, o.
//
// Prepended by src/kernels/lstm.rs: HID (hidden size), WG (threads), HAS_INIT, and
// `struct Params` (LstmParams: steps in this chunk, batch, t0 the chunk's first step).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gx: array<f32>;    // [T, B, 4H]
@group(0) @binding(2) var<storage, read> w_hh: array<f32>;  // [4H, H]
@group(0) @binding(3) var<storage, read> h0: array<f32>;    // [B, H]
@group(0) @binding(4) var<storage, read> c0: array<f32>;    // [B, H]
@group(0) @binding(5) var<storage, read_write> y: array<f32>;   // [T, B, H]
@group(0) @binding(6) var<storage, read_write> h_n: array<f32>; // [B, H]
@group(0) @binding(7) var<storage, read_write> c_n: array<f32>; // [B, H]

var<workgroup> gates: array<f32, 4 * HID>;
var<workgroup> h: array<f32, HID>;
var<workgroup> c: array<f32, HID>;

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// tanh from exp(-2|x|), which cannot overflow (some drivers' tanh gives NaN for large |x|).
fn tanh_stable(x: f32) -> f32 {
    let e = exp(-2.0 * abs(x));
    return sign(x) * (1.0 - e) / (1.0 + e);
}

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.x;
    let tid = lid.x;
    for (var j = tid; j < HID; j += WG) {
        if (p.t0 > 0u) {
            h[j] = y[((p.t0 - 1u) * p.batch + b) * HID + j];
            c[j] = c_n[b * HID + j];
        } else if (HAS_INIT) {
            h[j] = h0[b * HID + j];
            c[j] = c0[b * HID + j];
        } else {
            h[j] = 0.0;
            c[j] = 0.0;
        }
    }
    workgroupBarrier();
    for (var t = p.t0; t < p.t0 + p.steps; t++) {
        let g_base = (t * p.batch + b) * 4u * HID;
        for (var r = tid; r < 4u * HID; r += WG) {
            var acc = gx[g_base + r];
            for (var k = 0u; k < HID; k++) {
                acc = fma(w_hh[r * HID + k], h[k], acc);
            }
            gates[r] = acc;
        }
        workgroupBarrier();
        for (var j = tid; j < HID; j += WG) {
            let ig = sigmoid(gates[j]);
            let fg = sigmoid(gates[HID + j]);
            let gg = tanh_stable(gates[2u * HID + j]);
            let og = sigmoid(gates[3u * HID + j]);
            let cn = fg * c[j] + ig * gg;
            let hn = og * tanh_stable(cn);
            c[j] = cn;
            h[j] = hn;
            y[(t * p.batch + b) * HID + j] = hn;
        }
        workgroupBarrier();
    }
    for (var j = tid; j < HID; j += WG) {
        h_n[b * HID + j] = h[j];
        c_n[b * HID + j] = c[j];
    }
}
