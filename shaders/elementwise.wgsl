// Element-wise arithmetic on same-shaped tensors. average: out = (a + b) / 2 (MRG-Net averages
// each arm's TCN and LSTM outputs).
//
// Prepended by src/kernels/elementwise.rs: WG, and `struct Params` (ElementwiseParams).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> output: array<f32>;

@compute @workgroup_size(WG)
fn average(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    if (idx >= p.n) {
        return;
    }
    output[idx] = (a[idx] + b[idx]) * 0.5;
}
