//! A trial's inputs as the model takes them: checked (the whole-trial run's and, through
//! [`input_problem`], a stream's sample), each arm branch's built from the arms' rows
//! ([`arm_input`], both schedules), and uploaded into pooled buffers.

use crate::config::{InputMode, ModelConfig};
use crate::error::{Error, Result};
use crate::gpu::{BufferPool, Tensor};
use crate::trial::{Inputs, Video};

use super::Session;

impl Session {
    /// The trial's inputs, and its runs at the model's other speeds (`meta.speeds`), each with
    /// the nearest of its samples to each of the trial's.
    pub(super) fn check_inputs(&self, x: &Inputs) -> Result<()> {
        self.check_run(x)?;
        let others = self.meta.other_speeds();
        let given: Vec<f64> = x.speeds.iter().map(|r| r.speed).collect();
        if given != others {
            return Err(Error::shape(
                "inputs",
                format!(
                    "the model runs at speeds {:?}: the inputs need runs at {others:?}, and have {given:?}",
                    self.meta.speeds
                ),
            ));
        }
        for run in &x.speeds {
            let at = format!("the run at speed {}", run.speed);
            if !run.inputs.speeds.is_empty() {
                return Err(Error::shape("inputs", format!("{at} has runs of its own")));
            }
            self.check_run(&run.inputs)
                .map_err(|e| Error::shape("inputs", format!("{at}: {e}")))?;
            if run.nearest.len() != x.t || run.nearest.iter().any(|&i| i >= run.inputs.t) {
                return Err(Error::shape(
                    "inputs",
                    format!(
                        "{at}: it needs, for each of the trial's {} samples, one of its {} samples",
                        x.t, run.inputs.t
                    ),
                ));
            }
        }
        Ok(())
    }

    /// One run's inputs: samples of each input the variant takes, of their sizes, finite.
    fn check_run(&self, x: &Inputs) -> Result<()> {
        let cfg = &self.meta.model;
        if x.t == 0 {
            return Err(Error::shape("inputs", "the trial has no samples"));
        }
        let check = |what: &str, data: Option<&Vec<f32>>, per: usize| -> Result<()> {
            match input_problem(cfg, what, data.map(|d| &d[..]), x.t, per) {
                Some(m) => Err(Error::shape("inputs", m)),
                None => Ok(()),
            }
        };
        if cfg.variant.uses_video() {
            match (&x.video, cfg.input_mode) {
                (Some(Video::Features(f)), InputMode::Features) => {
                    check("video features", Some(f), cfg.feature_dim)?
                }
                (Some(Video::Frames(f)), InputMode::Frames) => {
                    check("video frames", Some(f), 3 * cfg.image_size * cfg.image_size)?
                }
                (None, _) => {
                    return Err(Error::shape(
                        "inputs",
                        format!("variant {} needs video", cfg.variant.name()),
                    ))
                }
                (Some(_), mode) => {
                    return Err(Error::shape(
                        "inputs",
                        format!("this model takes video as {mode:?}"),
                    ))
                }
            }
        }
        if cfg.variant.uses_kinematics() {
            check("left-arm kinematics", x.left.as_ref(), cfg.arm_dim)?;
            check("right-arm kinematics", x.right.as_ref(), cfg.arm_dim)?;
        }
        Ok(())
    }

    /// The trial's inputs in pooled buffers: the video features `[T, D]` (frames mode: from
    /// ResNet-18, chunk by chunk, each in its own submit, since a trial's frames rarely fit one
    /// storage binding) and each arm branch's input `[T, C]`.
    pub(super) fn upload_inputs(&self, pool: &mut BufferPool, x: &Inputs) -> Result<NodeInputs> {
        let (ctx, cfg, t) = (&self.ctx, &self.meta.model, x.t);
        // Members share a config, so the first says what the inputs are.
        let first = self.only();
        let video = match (&x.video, &first.resnet) {
            (Some(Video::Frames(frames)), Some(net)) => {
                Some(net.features(ctx, pool, frames, t, cfg)?)
            }
            (Some(Video::Features(f)), None) if first.video_tcn.is_some() => {
                let u = pool.get(ctx, "input.video", &[t, cfg.feature_dim])?;
                ctx.write(&u, f)?;
                Some(u)
            }
            _ => None,
        };
        let mut arms = Vec::new();
        for (name, _) in &first.arms {
            let data = arm_input(name, x.left.as_deref(), x.right.as_deref(), cfg.arm_dim)?;
            let input = pool.get(ctx, &format!("input.{name}"), &[t, data.len() / t])?;
            ctx.write(&input, &data)?;
            arms.push(input);
        }
        Ok(NodeInputs { video, arms })
    }
}

/// A trial's inputs on the GPU, in the order the nodes are built.
pub(super) struct NodeInputs {
    pub(super) video: Option<Tensor>,
    pub(super) arms: Vec<Tensor>,
}

/// What is wrong with an input the variant takes, if anything: missing, not `rows` rows of
/// `per` values, or not finite. A trial's run (`rows` its samples) and a stream's sample (one
/// row) check their inputs with it.
pub(crate) fn input_problem(
    cfg: &ModelConfig,
    what: &str,
    data: Option<&[f32]>,
    rows: usize,
    per: usize,
) -> Option<String> {
    let expected = match rows {
        1 => format!("{per}"),
        _ => format!("{rows} samples x {per}"),
    };
    match data {
        None => Some(format!("variant {} needs {what}", cfg.variant.name())),
        Some(d) if d.len() != rows * per => Some(format!(
            "{what} has {} values, expected {expected}",
            d.len()
        )),
        Some(d) if d.iter().any(|v| !v.is_finite()) => {
            Some(format!("{what} contains NaN or infinity"))
        }
        Some(_) => None,
    }
}

/// An arm branch's input from the arms' rows (`[T, a]` each; one row for a stream's sample):
/// both side by side, row by row, for `tcn_kv_nosplit`'s one branch (`k`), or one arm's. The
/// whole-trial run and the stream both take their branches' inputs from here.
pub(crate) fn arm_input(
    branch: &str,
    left: Option<&[f32]>,
    right: Option<&[f32]>,
    a: usize,
) -> Result<Vec<f32>> {
    match (branch, left, right) {
        ("k", Some(l), Some(r)) => Ok(l
            .chunks(a)
            .zip(r.chunks(a))
            .flat_map(|(x, y)| x.iter().chain(y).copied())
            .collect()),
        ("k_left", Some(l), _) => Ok(l.to_vec()),
        ("k_right", _, Some(r)) => Ok(r.to_vec()),
        _ => Err(Error::usage(format!("no kinematics for branch {branch}"))),
    }
}
