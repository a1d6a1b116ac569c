//! One trial as the model sees it: its inputs at the model's sample rate, and what an inference
//! returns. A leaf, so the readers in `io` and the model in `model` share it without
//! depending on each other.

use std::collections::HashMap;

/// The video input of one trial.
#[derive(Debug, Clone)]
pub enum Video {
    /// `[T, feature_dim]` precomputed per-sample features.
    Features(Vec<f32>),
    /// `[T, 3, S, S]` frames, resized and normalised (see `io::frames`).
    Frames(Vec<f32>),
}

/// One trial's inputs at the model's sample rate, already aligned: `t` samples of each.
#[derive(Debug, Clone)]
pub struct Inputs {
    pub t: usize,
    pub video: Option<Video>,
    /// `[T, arm_dim]` z-scored arm inputs (see `io::kinematics`).
    pub left: Option<Vec<f32>>,
    pub right: Option<Vec<f32>>,
    /// The trial at each of the model's speeds other than 1 (weights format 8 `speeds`), in
    /// their order; empty for a model without.
    pub speeds: Vec<SpeedRun>,
}

/// The trial as if performed at another speed: the inputs at the rows a run at that speed
/// takes (`WeightsMeta::speed_rows`), and for each of the trial's own samples, the index of
/// this run's sample nearest it in time (the later of two as near).
#[derive(Debug, Clone)]
pub struct SpeedRun {
    pub speed: f64,
    /// Its samples' inputs; its own `speeds` are empty.
    pub inputs: Inputs,
    pub nearest: Vec<usize>,
}

/// What one inference returns.
#[derive(Debug, Clone)]
pub struct Outputs {
    pub t: usize,
    pub classes: usize,
    /// `[T, classes]`; an ensemble's: the log of its members' mean probabilities.
    pub logits: Vec<f32>,
    /// `[T, classes]`, softmax of the logits (an ensemble's: its members' mean).
    pub probs: Vec<f32>,
    /// The argmax of `probs`, or with `min_segment` (weights format 7) those labels with
    /// shorter segments merged into a neighbour (`model::segments`).
    pub labels: Vec<usize>,
    /// Filled by `Session::run_with_intermediates`: `u`, `s`, `k_left`, `k_right` or `k`,
    /// `gcn<i>`, named as in the training tool's golden vectors; an ensemble's member i's as
    /// `member<i>.u`, ..., with its logits, `member<i>.logits`.
    pub intermediates: HashMap<String, Vec<f32>>,
}
