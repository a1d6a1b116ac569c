// An LSTM's gate activations, shared by shaders/lstm.wgsl and shaders/lstm_step.wgsl (prepended
// to each by src/kernels/mod.rs), so the whole-trial run and the stream squash alike.

fn sigmoid(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// tanh from exp(-2|x|), which cannot overflow (some drivers' tanh gives NaN for large |x|).
fn tanh_stable(x: f32) -> f32 {
    let e = exp(-2.0 * abs(x));
    return sign(x) * (1.0 - e) / (1.0 + e);
}
