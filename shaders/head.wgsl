// The classifier's tail on [R, C] logits, fused: row softmax (max-subtracted) and row argmax
// (first maximum wins, as torch.argmax). One thread per row: C is the number of gestures.
//
// Prepended by src/kernels/head.rs: WG, and `struct Params` (HeadParams).

@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> logits: array<f32>;

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

@group(0) @binding(2) var<storage, read_write> probs: array<f32>;
@group(0) @binding(3) var<storage, read_write> labels: array<u32>;

@compute @workgroup_size(WG)
fn softmax_argmax(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let r = linear_id(gid, nwg);
    if (r >= p.rows) {
        return;
    }
    let base = r * p.cols;
    var m = logits[base];
    var best = 0u;
    for (var c = 1u; c < p.cols; c++) {
        if (logits[base + c] > m) {
            m = logits[base + c];
            best = c;
        }
    }
    labels[r] = best;
    var sum = 0.0;
    for (var c = 0u; c < p.cols; c++) {
        sum += exp(logits[base + c] - m);
    }
    for (var c = 0u; c < p.cols; c++) {
        probs[base + c] = exp(logits[base + c] - m) / sum;
    }
}
