// The small ops of Lea's ED-TCN on [B, C, T] tensors: channel normalisation (ReLU, then divide
// each time step's vector by its max over channels + 1e-5), max-pool over time by a factor in
// ceil mode (a last, partial window keeps what it has: the model runs each level at its real
// length, see docs/model.md) and nearest upsampling by a factor to an explicit length (the
// next level's real length, at most T * factor).
//
// Prepended by src/kernels/tcn.rs: WG, and `struct Params` (TcnParams).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> output: array<f32>;

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

// One thread per (b, t): reads the column twice (max, then scale).
@compute @workgroup_size(WG)
fn channel_norm(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.batch * p.t_in) {
        return;
    }
    let b = idx / p.t_in;
    let t = idx % p.t_in;
    let base = b * p.c * p.t_in + t;
    var m = 0.0;
    for (var ch = 0u; ch < p.c; ch++) {
        m = max(m, input[base + ch * p.t_in]);
    }
    let inv = 1.0 / (m + 1e-5);
    for (var ch = 0u; ch < p.c; ch++) {
        output[base + ch * p.t_in] = max(input[base + ch * p.t_in], 0.0) * inv;
    }
}

@compute @workgroup_size(WG)
fn max_pool_time(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.batch * p.c * p.t_out) {
        return;
    }
    let row = idx / p.t_out;
    let t = idx % p.t_out;
    var best = -3.402823e38;
    // Window t starts at t * factor - shift, clipped to the row.
    let start = max(t * p.factor, p.shift) - p.shift;
    let end = min(t * p.factor + p.factor - p.shift, p.t_in);
    for (var j = start; j < end; j++) {
        best = max(best, input[row * p.t_in + j]);
    }
    output[idx] = best;
}

@compute @workgroup_size(WG)
fn upsample_time(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.batch * p.c * p.t_out) {
        return;
    }
    let row = idx / p.t_out;
    let t = idx % p.t_out;
    output[idx] = input[row * p.t_in + t / p.factor];
}
