// One step of a causal ED-TCN level, for a batch of streams: one new output of a temporal
// convolution from a ring buffer of its recent inputs, its channel normalisation, the pooling
// of two consecutive outputs (an LSTM's step is shaders/lstm_step.wgsl's).
//
// Every step kernel but the layouts takes one row of workgroups per row of the batch (y is the
// row) and reads that row's place in this step from `table[p.site + row]`: (taken, newest or a,
// out_offset, b). A row is one stream of one ensemble member (row = member * streams + stream;
// a single model has one member), and `taken` is 0 where the row does not take this step at
// this tick (its level is not due, or its stream was not pushed), else its member + 1, whose
// block of the stacked weights it reads. A row that does not take the step writes nothing, so
// streams at any phase, and every member, share one dispatch per step. Each row's ring, pair
// and output occupy their own block of `ring_len * cin_padded`, `pair_batch` and `out_batch`
// values.
//
// conv_step: out[out_offset + o] = bias[m, o] + sum_k sum_i W[o, i, k] * in[j_k, i] with
//   j_k = newest - (K - 1) + k the input stream's index under tap k, W and bias the row's
//   member's (taps before the stream's start are the causal zero padding). The ring holds the
//   *source* stream at slots (index mod ring_len); `up` = 2 reads each source value twice
//   (the decoder's nearest upsampling): in[j] = source[j / up]. One invocation per output, in workgroups of WG, so
//   that a step's outputs spread over a device's cores, each reading vec4s: the weights in step
//   layout [cout, k, cin_padded] (made by step_layout), ring rows of cin_padded, channels
//   padded with zeros to a multiple of 4. On a 2-core software adapter this ran 2 to 2.3x
//   faster than scalar loads, and a workgroup for all outputs, or a workgroup per output with
//   its threads splitting the sum, slower than either. A dispatch sums the taps k_begin..k_end
//   (src/kernels/stream.rs splits a wide row's taps so that no invocation runs past the loop
//   iterations a driver allows, and a zero-delay stream a deep step's over two pushes,
//   src/model/stream/spread.rs); one from k_begin > 0 adds to what the one before it left.
// step_layout: W [cout, cin, k] (PyTorch's) -> [cout, k, cin_padded], the padding zeros, at
//   `base` (a member's block of the stacked weights).
// norm_step: Lea's channel normalisation of out[out_offset ..][.. cout] in place (ReLU, then
//   divide by the max over channels + 1e-5), in one workgroup per row.
// pool_step: out[out_offset + c] = max(pair[a + c], pair[b + c]).
//
// Prepended by src/kernels/stream.rs: WG and `struct Params` (StreamParams).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> pair: array<f32>;         // pool_step: [2, C]
@group(0) @binding(2) var<storage, read> weight: array<f32>;       // step_layout: [cout, cin, k]
@group(0) @binding(3) var<storage, read> bias: array<f32>;         // [members, cout]
@group(0) @binding(4) var<storage, read_write> out: array<f32>;
@group(0) @binding(5) var<storage, read> ring: array<vec4<f32>>;   // [ring_len, cin_padded / 4]
@group(0) @binding(6) var<storage, read> step_w: array<vec4<f32>>; // [members, cout, k, cin_padded / 4]
@group(0) @binding(7) var<storage, read> table: array<vec4<u32>>;  // [sites x rows]

var<workgroup> red: array<f32, WG>;

@compute @workgroup_size(WG)
fn conv_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o = gid.x;
    let e = table[p.site + gid.y];
    if (o >= p.cout || e.x == 0u) {
        return;
    }
    let newest = e.y;
    let at = gid.y * p.out_batch + e.z;
    let c4 = p.cin_padded / 4u;
    let base = gid.y * p.ring_len * c4;
    // The row's member's block of the stacked weights and biases.
    let m = e.x - 1u;
    let wm = m * p.cout * p.k * c4;
    var acc = bias[m * p.cout + o];
    if (p.k_begin > 0u) {
        acc = out[at + o];
    }
    for (var k = p.k_begin; k < p.k_end; k++) {
        // j = newest + k - (k_size - 1), skipped while negative (before the stream began).
        if (newest + k + 1u < p.k) {
            continue;
        }
        let j = newest + k + 1u - p.k;
        let row = base + ((j / p.up) % p.ring_len) * c4;
        let w0 = wm + (o * p.k + k) * c4;
        for (var i = 0u; i < c4; i++) {
            acc += dot(step_w[w0 + i], ring[row + i]);
        }
    }
    out[at + o] = acc;
}

@compute @workgroup_size(WG)
fn step_layout(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    if (idx >= p.cout * p.k * p.cin_padded) {
        return;
    }
    let i = idx % p.cin_padded;
    let k = (idx / p.cin_padded) % p.k;
    let o = idx / (p.cin_padded * p.k);
    var v = 0.0;
    if (i < p.cin) {
        v = weight[(o * p.cin + i) * p.k + k];
    }
    out[p.base + idx] = v;
}

@compute @workgroup_size(WG)
fn norm_step(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let tid = lid.x;
    // A stream that does not take the step reads its block but writes nothing: the barriers
    // stay in uniform control flow.
    let e = table[p.site + wid.y];
    let at0 = wid.y * p.out_batch + e.z;
    var m = 0.0;
    for (var o = tid; o < p.cout; o += WG) {
        m = max(m, out[at0 + o]);
    }
    red[tid] = m;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s = s / 2u) {
        if (tid < s) {
            red[tid] = max(red[tid], red[tid + s]);
        }
        workgroupBarrier();
    }
    let inv = 1.0 / (red[0] + 1e-5);
    if (e.x == 0u) {
        return;
    }
    for (var o = tid; o < p.cout; o += WG) {
        let at = at0 + o;
        out[at] = max(out[at], 0.0) * inv;
    }
}

@compute @workgroup_size(WG)
fn pool_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    let e = table[p.site + gid.y];
    if (c >= p.cout || e.x == 0u) {
        return;
    }
    let src = gid.y * p.pair_batch;
    out[gid.y * p.out_batch + e.z + c] = max(pair[src + e.y + c], pair[src + e.w + c]);
}

// conv_step_cpu and norm_step_cpu: the family for software adapters (`KernelFamily::Cpu`).
// conv_step_cpu: each invocation computes 4 consecutive outputs, so that one vec4 of the ring
// feeds four dot products (conv_step reads it once per output). norm_step_cpu: one invocation
// takes the max over the step's outputs, then scales them, with no barrier (norm_step's tree
// reduction meets at log2(WG) + 1 of them).

// Outputs o0..o0 + 3 of row `y`'s step at entry `e` (clamped to the last output): `acc` plus the
// taps k_begin..k_end of the row's member's weights. As conv_step, taps before the stream began
// are skipped.
fn taps4(y: u32, e: vec4<u32>, o0: u32, acc0: vec4<f32>) -> vec4<f32> {
    let newest = e.y;
    let c4 = p.cin_padded / 4u;
    let base = y * p.ring_len * c4;
    let last = p.cout - 1u;
    let wm = (e.x - 1u) * p.cout * p.k * c4;
    let w0 = wm + o0 * p.k * c4;
    let w1 = wm + min(o0 + 1u, last) * p.k * c4;
    let w2 = wm + min(o0 + 2u, last) * p.k * c4;
    let w3 = wm + min(o0 + 3u, last) * p.k * c4;
    var acc = acc0;
    for (var k = p.k_begin; k < p.k_end; k++) {
        if (newest + k + 1u < p.k) {
            continue;
        }
        let j = newest + k + 1u - p.k;
        let row = base + ((j / p.up) % p.ring_len) * c4;
        let kc = k * c4;
        for (var i = 0u; i < c4; i++) {
            let r = ring[row + i];
            acc += vec4<f32>(dot(step_w[w0 + kc + i], r), dot(step_w[w1 + kc + i], r), dot(step_w[w2 + kc + i], r), dot(step_w[w3 + kc + i], r));
        }
    }
    return acc;
}

// The biases of outputs o0..o0 + 3 (clamped to the last) of member m.
fn bias4(m: u32, o0: u32) -> vec4<f32> {
    let b = m * p.cout;
    let last = p.cout - 1u;
    return vec4<f32>(bias[b + o0], bias[b + min(o0 + 1u, last)], bias[b + min(o0 + 2u, last)], bias[b + min(o0 + 3u, last)]);
}

@compute @workgroup_size(WG)
fn conv_step_cpu(@builtin(global_invocation_id) gid: vec3<u32>) {
    let o0 = gid.x * 4u;
    let e = table[p.site + gid.y];
    if (o0 >= p.cout || e.x == 0u) {
        return;
    }
    let at = gid.y * p.out_batch + e.z;
    var acc = bias4(e.x - 1u, o0);
    if (p.k_begin > 0u) {
        let last = p.cout - 1u;
        acc = vec4<f32>(out[at + o0], out[at + min(o0 + 1u, last)], out[at + min(o0 + 2u, last)], out[at + min(o0 + 3u, last)]);
    }
    acc = taps4(gid.y, e, o0, acc);
    for (var q = 0u; q < 4u; q++) {
        if (o0 + q < p.cout) {
            out[at + o0 + q] = acc[q];
        }
    }
}

// conv_norm_step_cpu: conv_step_cpu and its channel norm in one dispatch, for a step whose
// outputs fit one workgroup (cout <= 4 WG) and whose remaining taps one dispatch sums: each invocation's
// 4 outputs go to workgroup memory, one barrier, then every invocation takes the max over all
// of them and writes its own scaled. A separate norm dispatch cost a software adapter more than
// the barrier. A row that does not take the step computes but writes nothing, so that the
// barrier stays in uniform control flow.
var<workgroup> outs: array<vec4<f32>, WG>;

@compute @workgroup_size(WG)
fn conv_norm_step_cpu(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let o0 = lid.x * 4u;
    let e = table[p.site + gid.y];
    let live = o0 < p.cout;
    let at = gid.y * p.out_batch + e.z;
    var acc = vec4<f32>(0.0);
    if (live && e.x != 0u) {
        // Taps from k_begin > 0 add to the sum an earlier dispatch left (a zero-delay
        // stream's deep step, its older taps summed at the pushes before: model::stream).
        var acc0 = bias4(e.x - 1u, o0);
        if (p.k_begin > 0u) {
            let last = p.cout - 1u;
            acc0 = vec4<f32>(out[at + o0], out[at + min(o0 + 1u, last)], out[at + min(o0 + 2u, last)], out[at + min(o0 + 3u, last)]);
        }
        acc = taps4(gid.y, e, o0, acc0);
    }
    // ReLU first: the max is over non-negative values (lanes past cout hold copies of the
    // last output, and invocations past them zeros).
    acc = max(acc, vec4<f32>(0.0));
    outs[lid.x] = acc;
    workgroupBarrier();
    if (!live || e.x == 0u) {
        return;
    }
    var mx = 0.0;
    for (var q = 0u; q < (p.cout + 3u) / 4u; q++) {
        let v = outs[q];
        mx = max(mx, max(max(v.x, v.y), max(v.z, v.w)));
    }
    let inv = 1.0 / (mx + 1e-5);
    for (var q = 0u; q < 4u; q++) {
        if (o0 + q < p.cout) {
            out[at + o0 + q] = acc[q] * inv;
        }
    }
}

@compute @workgroup_size(1)
fn norm_step_cpu(@builtin(global_invocation_id) gid: vec3<u32>) {
    let e = table[p.site + gid.y];
    if (e.x == 0u) {
        return;
    }
    let at0 = gid.y * p.out_batch + e.z;
    var m = 0.0;
    for (var o = 0u; o < p.cout; o++) {
        m = max(m, out[at0 + o]);
    }
    let inv = 1.0 / (m + 1e-5);
    for (var o = 0u; o < p.cout; o++) {
        let at = at0 + o;
        out[at] = max(out[at], 0.0) * inv;
    }
}
