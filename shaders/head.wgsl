// The classifier's tail (C, the number of gestures, is small; src/kernels/head.rs refuses a C
// whose loops would run past what a dispatch may):
// - softmax_argmax, one thread per row: [R, C] logits x -> row softmax y (max-subtracted) and
//   row argmax labels (first maximum wins, as torch.argmax);
// - member_stats, one thread per (row, member), then ensemble_logits, one per output: an
//   ensemble's members' logits x [R, K * C] (member k of row r in columns k * C to
//   k * C + C - 1; p.members = K) -> stats [R, K, 2], each member's max and log of the sum of
//   exps, -> y [R, C], the log of the members' mean class probabilities, as a log-mean-exp of
//   their log-softmaxes, which stays finite where a probability underflows to 0. Its softmax
//   (softmax_argmax) is that mean. The stats apart, no thread loops over C more than once.
//
// Prepended by src/kernels/head.rs: WG, and `struct Params` (HeadParams).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> labels: array<u32>;
@group(0) @binding(4) var<storage, read_write> stats: array<f32>;

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

@compute @workgroup_size(WG)
fn softmax_argmax(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_id(gid, nwg);
    if (r >= p.rows) {
        return;
    }
    let base = r * p.cols;
    var m = x[base];
    var best = 0u;
    for (var c = 1u; c < p.cols; c++) {
        if (x[base + c] > m) {
            m = x[base + c];
            best = c;
        }
    }
    labels[r] = best;
    var sum = 0.0;
    for (var c = 0u; c < p.cols; c++) {
        sum += exp(x[base + c] - m);
    }
    for (var c = 0u; c < p.cols; c++) {
        y[base + c] = exp(x[base + c] - m) / sum;
    }
}

@compute @workgroup_size(WG)
fn member_stats(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    // Member k of row r: its C logits start at (r * K + k) * C.
    let idx = linear_id(gid, nwg);
    if (idx >= p.rows * p.members) {
        return;
    }
    let start = idx * p.cols;
    var m = x[start];
    for (var j = 1u; j < p.cols; j++) {
        m = max(m, x[start + j]);
    }
    var sum = 0.0;
    for (var j = 0u; j < p.cols; j++) {
        sum += exp(x[start + j] - m);
    }
    stats[2u * idx] = m;
    stats[2u * idx + 1u] = log(sum);
}

// The log-softmax of class c of member k of row r.
fn log_softmax(r: u32, k: u32, c: u32) -> f32 {
    let idx = r * p.members + k;
    return x[idx * p.cols + c] - stats[2u * idx] - stats[2u * idx + 1u];
}

@compute @workgroup_size(WG)
fn ensemble_logits(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.rows * p.cols) {
        return;
    }
    let r = idx / p.cols;
    let c = idx % p.cols;
    var top = log_softmax(r, 0u, c);
    for (var k = 1u; k < p.members; k++) {
        top = max(top, log_softmax(r, k, c));
    }
    var sum = 0.0;
    for (var k = 0u; k < p.members; k++) {
        sum += exp(log_softmax(r, k, c) - top);
    }
    y[idx] = top + log(sum / f32(p.members));
}
