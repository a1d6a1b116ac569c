// The recurrent part of an LSTM layer: one workgroup per batch element walks a chunk of steps
// [t0, t0 + steps), keeping h and c in workgroup memory. Long sequences are split into chunks
// (one dispatch each, see src/kernels/lstm.rs): a chunk starts from the state the previous one
// left, h from y[t0 - 1] and c from c_n. The input projection
// gx[t, b, :] = x[t, b, :] W_ih^T + b_ih + b_hh is computed before, for all steps at once, by
// the matmul kernel. Gate order is PyTorch's: i, f, g, o.
//
// Prepended by src/kernels/lstm.rs: HID (hidden size), WG and CPU_WG (threads), and
// `struct Params` (LstmParams: steps in this chunk, batch, t0 the chunk's first step); the gate
// activations are shaders/gates.wgsl's.

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> gx: array<f32>;    // [T, B, 4H]
@group(0) @binding(2) var<storage, read> w_hh: array<f32>;  // [4H, H]
@group(0) @binding(5) var<storage, read_write> y: array<f32>;   // [T, B, H]
@group(0) @binding(6) var<storage, read_write> h_n: array<f32>; // [B, H]
@group(0) @binding(7) var<storage, read_write> c_n: array<f32>; // [B, H]
@group(0) @binding(8) var<storage, read> w_units: array<vec4<f32>>; // main_cpu: [H, H] of gates

var<workgroup> gates: array<f32, 4 * HID>;
var<workgroup> h: array<f32, HID>;
var<workgroup> c: array<f32, HID>;

@compute @workgroup_size(WG)
fn main(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.x;
    let tid = lid.x;
    for (var j = tid; j < HID; j += WG) {
        if (p.t0 > 0u) {
            h[j] = y[((p.t0 - 1u) * p.batch + b) * HID + j];
            c[j] = c_n[b * HID + j];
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

// main_cpu: the family for software adapters (`KernelFamily::Cpu`). A software adapter runs a
// workgroup as SIMD lanes on one CPU thread, where every barrier switches between the lanes'
// groups and every load is paid per lane; `main`'s 256 threads meet at three barriers a step.
// Here one SIMD-wide workgroup of CPU_WG lanes walks the steps, lane l owning the hidden units
// l, l + CPU_WG, ...: it computes all four gates of its unit from vec4 loads of w_units
// (w_hh re-laid at upload as [unit][k][gate], so one load gives the four gates' weights for one
// k) and of h (vec4s of workgroup memory), so the gates never leave its registers. h is double
// buffered by the step's parity, so one barrier a step suffices; c stays with its lane.
// Needs HID % 4 == 0.

var<workgroup> h4: array<vec4<f32>, (2u * HID + 3u) / 4u>;
var<workgroup> c_own: array<f32, HID>;

@compute @workgroup_size(CPU_WG)
fn main_cpu(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.x;
    let tid = lid.x;
    let q = HID / 4u;
    // The state before the chunk's first step goes into the buffer that step reads.
    let first = (p.t0 & 1u) * q;
    for (var j = tid; j < HID; j += CPU_WG) {
        var hv = 0.0;
        var cv = 0.0;
        if (p.t0 > 0u) {
            hv = y[((p.t0 - 1u) * p.batch + b) * HID + j];
            cv = c_n[b * HID + j];
        }
        h4[first + j / 4u][j % 4u] = hv;
        c_own[j] = cv;
    }
    workgroupBarrier();
    for (var t = p.t0; t < p.t0 + p.steps; t++) {
        let read = (t & 1u) * q;
        let write = q - read;
        let g_base = (t * p.batch + b) * 4u * HID;
        for (var j = tid; j < HID; j += CPU_WG) {
            var acc = vec4<f32>(gx[g_base + j], gx[g_base + HID + j], gx[g_base + 2u * HID + j], gx[g_base + 3u * HID + j]);
            let w0 = j * HID;
            for (var k4 = 0u; k4 < q; k4++) {
                let hv = h4[read + k4];
                let k = w0 + 4u * k4;
                acc = fma(w_units[k], vec4<f32>(hv.x), acc);
                acc = fma(w_units[k + 1u], vec4<f32>(hv.y), acc);
                acc = fma(w_units[k + 2u], vec4<f32>(hv.z), acc);
                acc = fma(w_units[k + 3u], vec4<f32>(hv.w), acc);
            }
            let cn = sigmoid(acc.y) * c_own[j] + sigmoid(acc.x) * tanh_stable(acc.z);
            let hn = sigmoid(acc.w) * tanh_stable(cn);
            c_own[j] = cn;
            h4[write + j / 4u][j % 4u] = hn;
            y[(t * p.batch + b) * HID + j] = hn;
        }
        workgroupBarrier();
    }
    let last = ((p.t0 + p.steps) & 1u) * q;
    for (var j = tid; j < HID; j += CPU_WG) {
        h_n[b * HID + j] = h4[last + j / 4u][j % 4u];
        c_n[b * HID + j] = c_own[j];
    }
}
