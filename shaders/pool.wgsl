// 2-D pooling over NCHW tensors: max-pool (any window, stride, padding; padded cells never win)
// and global average pool ([B, C, H, W] -> [B, C]). One thread per output element.
//
// Prepended by src/kernels/pool.rs: WG (threads per workgroup), and `struct Params`
// (PoolParams; planes = batch * channels).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> output: array<f32>;

// Linear thread index over a grid that may be folded into 2-D (see grid_1d in Rust).
fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

@compute @workgroup_size(WG)
fn max_pool(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    let spatial = p.oh * p.ow;
    if (idx >= p.planes * spatial) {
        return;
    }
    let plane = idx / spatial;
    let oy = (idx % spatial) / p.ow;
    let ox = idx % p.ow;
    var best = -3.402823e38;
    for (var ky = 0u; ky < p.k; ky++) {
        let iy = i32(oy * p.s + ky) - i32(p.pad);
        if (iy < 0 || iy >= i32(p.h)) {
            continue;
        }
        for (var kx = 0u; kx < p.k; kx++) {
            let ix = i32(ox * p.s + kx) - i32(p.pad);
            if (ix < 0 || ix >= i32(p.w)) {
                continue;
            }
            best = max(best, input[(plane * p.h + u32(iy)) * p.w + u32(ix)]);
        }
    }
    output[idx] = best;
}

@compute @workgroup_size(WG)
fn global_avg_pool(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let plane = linear_id(gid, nwg);
    if (plane >= p.planes) {
        return;
    }
    let n = p.h * p.w;
    var sum = 0.0;
    for (var i = 0u; i < n; i++) {
        sum += input[plane * n + i];
    }
    output[plane] = sum / f32(n);
}
