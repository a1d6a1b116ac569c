// One streaming step of a one-layer LSTM (PyTorch's gates i, f, g, o) for a batch of rows (a row
// is one stream of one ensemble member), and the layout of its weights.
//
// lstm_step: for each row that takes the step (its entry `table[p.site + row]`, as the other
// step kernels', shaders/stream.wgsl: x = 0 where it does not, else its member + 1), from the
// row's input x_in[row] (IN values) and its h and c in hc_in[row] ([h, c], HID each) into
// hc_out[row] and y[row]; a row that does not take it copies its h and c over (the state is
// double buffered: a step reads one copy and writes the other) and leaves its y. One invocation
// per hidden unit and row, without barriers: it reads its unit's four gate weights as one vec4
// per input (lstm_w, the member's [HID, IN + HID + 1] of vec4s: W_ih's columns, W_hh's, then
// b_ih + b_hh), so the gates never leave its registers (a software adapter pays for every
// barrier and workgroup load). IN and HID are constants: with the loops' bounds read from the
// parameters instead, lavapipe took 6 ms a step for 64 units, against 0.07 ms.
// lstm_step_layout: one member's W_ih [4H, I], W_hh [4H, H] and bias [4H] (b_ih + b_hh) ->
// out[base + ((j * (IN + HID + 1) + col) * 4 + gate)], the gate weights of unit j side by side.
//
// Prepended by src/kernels/lstm_step.rs: WG, IN, HID and `struct Params` (LstmStepParams:
// `site`, `base`); the gate activations are shaders/gates.wgsl's.

@group(1) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> w_ih: array<f32>;           // lstm_step_layout: [4H, I]
@group(0) @binding(2) var<storage, read> w_hh: array<f32>;           // lstm_step_layout: [4H, H]
@group(0) @binding(3) var<storage, read> bias: array<f32>;           // lstm_step_layout: [4H]
@group(0) @binding(4) var<storage, read_write> out: array<f32>;      // layout: the weights; step: y [rows, H]
@group(0) @binding(5) var<storage, read> table: array<vec4<u32>>;    // [sites x rows]
@group(0) @binding(6) var<storage, read> x_in: array<f32>;           // [rows, I]
@group(0) @binding(7) var<storage, read> lstm_w: array<vec4<f32>>;   // [members, H, I + H + 1]
@group(0) @binding(8) var<storage, read> hc_in: array<f32>;          // [rows, 2H]
@group(0) @binding(9) var<storage, read_write> hc_out: array<f32>;   // [rows, 2H]

@compute @workgroup_size(WG)
fn lstm_step_layout(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let idx = gid.x + gid.y * nwg.x * WG;
    let cols = IN + HID + 1u;
    if (idx >= HID * cols * 4u) {
        return;
    }
    let gate = idx % 4u;
    let col = (idx / 4u) % cols;
    let r = gate * HID + idx / (4u * cols);
    var v = bias[r];
    if (col < IN) {
        v = w_ih[r * IN + col];
    } else if (col < IN + HID) {
        v = w_hh[r * HID + col - IN];
    }
    out[p.base + idx] = v;
}

@compute @workgroup_size(WG)
fn lstm_step(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    let row = gid.y;
    let h = HID;
    if (j >= h) {
        return;
    }
    let e = table[p.site + row];
    let hc = row * 2u * h;
    if (e.x == 0u) {
        hc_out[hc + j] = hc_in[hc + j];
        hc_out[hc + h + j] = hc_in[hc + h + j];
        return;
    }
    let cols = IN + h + 1u;
    let w0 = ((e.x - 1u) * h + j) * cols;
    var acc = lstm_w[w0 + cols - 1u];
    let x0 = row * IN;
    for (var i = 0u; i < IN; i++) {
        acc = fma(lstm_w[w0 + i], vec4<f32>(x_in[x0 + i]), acc);
    }
    let wh = w0 + IN;
    for (var k = 0u; k < h; k++) {
        acc = fma(lstm_w[wh + k], vec4<f32>(hc_in[hc + k]), acc);
    }
    let cn = sigmoid(acc.y) * hc_in[hc + h + j] + sigmoid(acc.x) * tanh_stable(acc.z);
    let hn = sigmoid(acc.w) * tanh_stable(cn);
    hc_out[hc + j] = hn;
    hc_out[hc + h + j] = cn;
    out[row * h + j] = hn;
}
