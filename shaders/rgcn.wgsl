// Relational graph convolution (Schlichtkrull et al.) over a batch of small graphs that share
// one structure (MRG-Net: one 3-node graph per time step).
//
// basis:     W_all[k, r*F_out + o] = sum_b coeff[r, b] * bases[b, k, o]  (W_r = sum_b a_rb V_b)
// (then the matmul kernel computes XW[g*N + j, r*F_out + o] = h_j W_r for every node and relation)
// aggregate: out[g, i, o] = bias[o] + sum over edges j -r-> i of norm * XW[g*N + j, r*F_out + o]
//            with norm = 1 / |N_i^r|, edges sorted by destination (CSR), optional ReLU.
//
// Prepended by src/kernels/rgcn.rs: WG, HAS_BIAS, RELU, and `struct Params` (RgcnParams).

@group(1) @binding(0) var<uniform> p: Params;

fn linear_id(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * WG;
}

@group(0) @binding(1) var<storage, read> in0: array<f32>;
@group(0) @binding(2) var<storage, read> in1: array<f32>;
@group(0) @binding(3) var<storage, read> in2: array<u32>;
@group(0) @binding(4) var<storage, read> in3: array<u32>;
@group(0) @binding(5) var<storage, read_write> out: array<f32>;

// in0 = bases [B, F_in, F_out], in1 = coeff [R, B]; in2, in3 unused.
@compute @workgroup_size(WG)
fn basis(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    let rels = p.relations;
    let nb = p.bases;
    let fin = p.fin;
    let fout = p.fout;
    if (idx >= fin * rels * fout) {
        return;
    }
    let k = idx / (rels * fout);
    let r = (idx / fout) % rels;
    let o = idx % fout;
    var acc = 0.0;
    for (var b = 0u; b < nb; b++) {
        acc = fma(in1[r * nb + b], in0[(b * fin + k) * fout + o], acc);
    }
    out[idx] = acc;
}

// in0 = XW [G*N, R*F_out], in1 = bias [F_out], in2 = offsets [N+1], in3 = edges [E, 3] as
// (src, relation, bitcast<u32>(norm)).
@compute @workgroup_size(WG)
fn aggregate(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = linear_id(gid, nwg);
    let graphs = p.graphs;
    let nodes = p.nodes;
    let rels = p.relations;
    let fout = p.fout;
    if (idx >= graphs * nodes * fout) {
        return;
    }
    let g = idx / (nodes * fout);
    let i = (idx / fout) % nodes;
    let o = idx % fout;
    var acc = 0.0;
    if (HAS_BIAS) {
        acc = in1[o];
    }
    for (var e = in2[i]; e < in2[i + 1u]; e++) {
        let src = in3[3u * e];
        let rel = in3[3u * e + 1u];
        let norm = bitcast<f32>(in3[3u * e + 2u]);
        acc = fma(norm, in0[(g * nodes + src) * rels * fout + rel * fout + o], acc);
    }
    if (RELU) {
        acc = max(acc, 0.0);
    }
    out[idx] = acc;
}
