// Data movement: batched 2-D transpose ([B, R, C] -> [B, C, R], e.g. time-major [T, C] to the
// channel-major [C, T] that temporal convolution reads), column concatenation (copy
// X[R, C_i] into Y[R, C_total] at a column offset; one dispatch per input) and a gather of rows
// (Y[r] = X[index[r]]: a run at another speed's outputs at the trial's own samples).
//
// Prepended by src/kernels/layout.rs: WG, and `struct Params` (LayoutParams).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> output: array<f32>;

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

// One thread per output element: writes are contiguous.
@compute @workgroup_size(WG)
fn transpose(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    let plane = p.rows * p.cols;
    if (idx >= p.batch * plane) {
        return;
    }
    let b = idx / plane;
    let c = (idx % plane) / p.rows;
    let r = idx % p.rows;
    output[idx] = input[b * plane + r * p.cols + c];
}

@compute @workgroup_size(WG)
fn concat_cols(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.rows * p.cols) {
        return;
    }
    let r = idx / p.cols;
    let c = idx % p.cols;
    output[r * p.out_cols + p.col_offset + c] = input[idx];
}

@group(0) @binding(3) var<storage, read> index: array<u32>;

// `p.rows` output rows of `p.cols`, each the input row (of `p.batch`) that `index` names; an
// index past the input (which the host refuses) reads the last row rather than out of bounds.
@compute @workgroup_size(WG)
fn gather_rows(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    if (idx >= p.rows * p.cols) {
        return;
    }
    let src = min(index[idx / p.cols], p.batch - 1u);
    output[idx] = input[src * p.cols + idx % p.cols];
}
