// The classifier's tail (C, the number of gestures, is small; src/kernels/head.rs refuses a C
// whose loops would run past what a dispatch may):
// - softmax_argmax, one thread per row: [R, C] logits x -> row softmax y (max-subtracted) and
//   row argmax labels (first maximum wins, as torch.argmax);
// - ensemble_logits, one thread per output: an ensemble's members' logits x [R, K * C] (member
//   k of row r in columns k * C to k * C + C - 1; p.members = K) -> y [R, C], the log of the
//   members' mean class probabilities, as a log-mean-exp of their log-softmaxes, which stays
//   finite where a probability underflows to 0. Its softmax (softmax_argmax) is that mean.
//
// Prepended by src/kernels/head.rs: WG, and `struct Params` (HeadParams).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> x: array<f32>;
@group(0) @binding(2) var<storage, read_write> y: array<f32>;
@group(0) @binding(3) var<storage, read_write> labels: array<u32>;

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

// The log-softmax of class c of the C logits at `start` (one member's, one row).
fn log_softmax(start: u32, c: u32) -> f32 {
    var m = x[start];
    for (var j = 1u; j < p.cols; j++) {
        m = max(m, x[start + j]);
    }
    var sum = 0.0;
    for (var j = 0u; j < p.cols; j++) {
        sum += exp(x[start + j] - m);
    }
    return x[start + c] - m - log(sum);
}

@compute @workgroup_size(WG)
fn ensemble_logits(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.rows * p.cols) {
        return;
    }
    let r = idx / p.cols;
    let c = idx % p.cols;
    let base = r * p.members * p.cols;
    var top = log_softmax(base, c);
    for (var k = 1u; k < p.members; k++) {
        top = max(top, log_softmax(base + k * p.cols, c));
    }
    var sum = 0.0;
    for (var k = 0u; k < p.members; k++) {
        sum += exp(log_softmax(base + k * p.cols, c) - top);
    }
    y[idx] = top + log(sum / f32(p.members));
}
