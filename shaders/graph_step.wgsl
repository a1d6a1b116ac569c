// A stream's tail for a batch of rows in one dispatch: each row's graph network (every R-GCN
// layer, ReLU after each, as shaders/rgcn.wgsl's basis-decomposed layers) and linear head, with
// its member's weights. A row is one sample of one stream of one ensemble member, rows
// member-major (row = member * per_member + t), so one dispatch serves every member; on a
// software adapter that replaces a gather, two dispatches a layer and a head for each member.
//
// graph_head_step: x = feat[row] ([NODES, H], the nodes side by side); for each layer l,
//   x_i <- relu(bias[m, l] + sum over edges j -r-> i of norm * x_j W[m, l, r]) (CSR by
//   destination, as rgcn.wgsl's aggregate); then logits = fc_w[m] x + fc_b[m] into
//   out[t, m * C ..][.. C], the members' logits side by side, as the ensemble's head reads them.
// graph_head_step4: the same, for H a multiple of 4 (the shipped models'), each invocation
//   computing 4 consecutive outputs of a node, whose weights are one vec4 (w_all4, the same
//   buffer), so that one load of x feeds four multiply-adds; each output's sums run in the same
//   order as graph_head_step's, so the two agree exactly.
// head_step: the head alone, for a variant without a graph.
// One workgroup per row, x in workgroup memory (two copies: a layer reads one and writes the
// other), a barrier after each layer. The sizes are constants: loops bounded by parameters ran
// a software adapter's LSTM step 90 times slower (shaders/lstm_step.wgsl).
//
// Prepended by src/kernels/graph_step.rs: WG, H, NODES, RELS, LAYERS, C and `struct Params`
// (GraphStepParams: `per_member` rows of each member, `members`).

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> feat: array<f32>;       // [members * per_member, NODES * H]
@group(0) @binding(2) var<storage, read> w_all: array<f32>;      // [members, LAYERS, H, RELS * H]
@group(0) @binding(3) var<storage, read> g_bias: array<f32>;     // [members, LAYERS, H]
@group(0) @binding(4) var<storage, read> offsets: array<u32>;    // [NODES + 1]
@group(0) @binding(5) var<storage, read> edges: array<u32>;      // [E, 3]: src, rel, bits of norm
@group(0) @binding(6) var<storage, read> fc_w: array<f32>;       // [members, C, NODES * H]
@group(0) @binding(7) var<storage, read> fc_b: array<f32>;       // [members, C]
@group(0) @binding(8) var<storage, read_write> out: array<f32>;  // [per_member, members * C]
@group(0) @binding(9) var<storage, read> w_all4: array<vec4<f32>>; // w_all, for graph_head_step4

const NH: u32 = NODES * H;

var<workgroup> x: array<f32, 2u * NH>;

// The row's nodes into x[0 ..][.. NH], for the whole workgroup (a barrier after).
fn load(row: u32, tid: u32) {
    for (var k = tid; k < NH; k += WG) {
        x[k] = feat[row * NH + k];
    }
    workgroupBarrier();
}

// The row's logits from x[at ..][.. NH].
fn head(row: u32, at: u32, tid: u32) {
    let m = row / p.per_member;
    let t = row % p.per_member;
    for (var c = tid; c < C; c += WG) {
        let w = (m * C + c) * NH;
        var acc = fc_b[m * C + c];
        for (var k = 0u; k < NH; k++) {
            acc = fma(fc_w[w + k], x[at + k], acc);
        }
        out[(t * p.members + m) * C + c] = acc;
    }
}

@compute @workgroup_size(WG)
fn graph_head_step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row = wid.x;
    let tid = lid.x;
    let m = row / p.per_member;
    load(row, tid);
    var cur = 0u;
    for (var l = 0u; l < LAYERS; l++) {
        let nxt = NH - cur;
        let wl = (m * LAYERS + l) * H;
        for (var q = tid; q < NH; q += WG) {
            let i = q / H;
            let o = q % H;
            var acc = g_bias[wl + o];
            for (var e = offsets[i]; e < offsets[i + 1u]; e++) {
                let src = cur + edges[3u * e] * H;
                let col = edges[3u * e + 1u] * H + o;
                var msg = 0.0;
                for (var k = 0u; k < H; k++) {
                    msg = fma(x[src + k], w_all[(wl + k) * RELS * H + col], msg);
                }
                acc = fma(bitcast<f32>(edges[3u * e + 2u]), msg, acc);
            }
            x[nxt + q] = max(acc, 0.0);
        }
        workgroupBarrier();
        cur = nxt;
    }
    head(row, cur, tid);
}

const H4: u32 = H / 4u;

@compute @workgroup_size(WG)
fn graph_head_step4(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row = wid.x;
    let tid = lid.x;
    let m = row / p.per_member;
    load(row, tid);
    var cur = 0u;
    for (var l = 0u; l < LAYERS; l++) {
        let nxt = NH - cur;
        let wl = (m * LAYERS + l) * H;
        for (var q = tid; q < NODES * H4; q += WG) {
            let i = q / H4;
            let o = (q % H4) * 4u;
            var acc = vec4<f32>(g_bias[wl + o], g_bias[wl + o + 1u], g_bias[wl + o + 2u], g_bias[wl + o + 3u]);
            for (var e = offsets[i]; e < offsets[i + 1u]; e++) {
                let src = cur + edges[3u * e] * H;
                let col = (edges[3u * e + 1u] * H + o) / 4u;
                var msg = vec4<f32>(0.0);
                for (var k = 0u; k < H; k++) {
                    msg = fma(vec4<f32>(x[src + k]), w_all4[(wl + k) * RELS * H4 + col], msg);
                }
                acc = fma(vec4<f32>(bitcast<f32>(edges[3u * e + 2u])), msg, acc);
            }
            let v = max(acc, vec4<f32>(0.0));
            let at = nxt + i * H + o;
            x[at] = v.x;
            x[at + 1u] = v.y;
            x[at + 2u] = v.z;
            x[at + 3u] = v.w;
        }
        workgroupBarrier();
        cur = nxt;
    }
    head(row, cur, tid);
}

@compute @workgroup_size(WG)
fn head_step(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_id) lid: vec3<u32>) {
    let row = wid.x;
    load(row, lid.x);
    head(row, 0u, lid.x);
}
