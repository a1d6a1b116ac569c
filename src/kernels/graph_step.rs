//! A stream's tail in one dispatch (`shaders/graph_step.wgsl`): for a batch of rows, each row's
//! graph network and linear head with its member's weights, every member's stacked, into the
//! members' logits side by side, as the ensemble's head takes them. The whole-trial run takes
//! the same layers as `rgcn_layer` and a matmul each; a stream's few rows a tick make their
//! dispatches most of the cost on a software adapter.

use super::rgcn::GraphBuffers;
use super::{dim, expect, f32_dims, within_budget, within_workgroup_memory, GRAPH_STEP};
use crate::error::{Error, Result};
use crate::gpu::{Binding, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/graph_step.wgsl`'s parameters (its sizes are constants): rows of each member,
    /// and members.
    pub struct GraphStepParams { per_member, members }
}

/// Threads of a row's workgroup: a hidden unit each (64 in the shipped models).
pub const WG: u32 = 64;

/// The kernels' bindings, the layers' weights at `weights`: floats (binding 2), or as vec4s
/// (binding 9) for `graph_head_step4`.
const fn bindings(weights: u32) -> [(u32, Binding); 8] {
    use Binding::{Read, ReadWrite};
    [
        (1, Read),
        (weights, Read),
        (3, Read),
        (4, Read),
        (5, Read),
        (6, Read),
        (7, Read),
        (8, ReadWrite),
    ]
}
const BINDINGS: &[(u32, Binding)] = &bindings(2);
const BINDINGS4: &[(u32, Binding)] = &bindings(9);

/// One member's tail: its graph's layers (`w_all [H, R * H]`, as `rgcn_basis` makes it, and
/// bias `[H]`; none for a variant without a graph) and its head (`fc_w [C, N * H]`, `fc_b [C]`).
pub struct MemberTail<'a> {
    pub layers: Vec<(&'a Tensor, &'a Tensor)>,
    pub fc_w: &'a Tensor,
    pub fc_b: &'a Tensor,
}

/// Every member's tail stacked, as [`graph_head_step`] reads it.
pub struct StepTail {
    graph: Option<(GraphBuffers, Tensor, Tensor)>,
    fc_w: Tensor,
    fc_b: Tensor,
    layers: usize,
    members: usize,
    nodes: usize,
    hidden: usize,
    classes: usize,
}

/// The members' tails stacked (once, when a session's first stream starts), with the graph
/// (`None` for a variant without one, whose members have no layers) of `nodes` nodes.
pub fn step_tail(
    rec: &mut Recorder,
    graph: Option<&GraphBuffers>,
    nodes: usize,
    members: &[MemberTail],
    name: &str,
) -> Result<StepTail> {
    let op = "graph_step_layout";
    let Some(first) = members.first() else {
        return Err(Error::shape(op, format!("'{name}' stacks no member")));
    };
    let [classes, nh] = f32_dims::<2>(op, first.fc_w)?;
    let (layers, hidden) = (first.layers.len(), nh / nodes.max(1));
    let rels = graph.map_or(0, |g| g.relations);
    if nodes == 0 || hidden * nodes != nh || graph.is_some_and(|g| g.nodes != nodes) {
        return Err(Error::shape(
            op,
            format!("'{name}': a head over {nh} values does not fit {nodes} nodes"),
        ));
    }
    if graph.is_none() != (layers == 0) {
        return Err(Error::shape(
            op,
            format!(
                "'{name}': {layers} graph layers, and a graph: {}",
                graph.is_some()
            ),
        ));
    }
    let ctx = rec.ctx();
    let m = members.len();
    let fc_w = ctx.zeros(&format!("{name}.fc_w"), &[m, classes, nh])?;
    let fc_b = ctx.zeros(&format!("{name}.fc_b"), &[m, classes])?;
    // A variant without a graph has no layers to stack.
    let layer_w = match graph {
        Some(g) => Some((
            g.clone(),
            ctx.zeros(
                &format!("{name}.w_all"),
                &[m, layers, hidden, rels * hidden],
            )?,
            ctx.zeros(&format!("{name}.bias"), &[m, layers, hidden])?,
        )),
        None => None,
    };
    for (i, t) in members.iter().enumerate() {
        expect(op, t.fc_w, &[classes, nh])?;
        expect(op, t.fc_b, &[classes])?;
        rec.copy_into(t.fc_w, &fc_w, i * classes * nh)?;
        rec.copy_into(t.fc_b, &fc_b, i * classes)?;
        if t.layers.len() != layers {
            return Err(Error::shape(
                op,
                format!(
                    "'{name}': member {i} has {} graph layers, member 0 {layers}",
                    t.layers.len()
                ),
            ));
        }
        for (l, (w, b)) in t.layers.iter().enumerate() {
            let (_, w_all, bias) = layer_w.as_ref().expect("layers only with a graph");
            expect(op, w, &[hidden, rels * hidden])?;
            expect(op, b, &[hidden])?;
            let at = i * layers + l;
            rec.copy_into(w, w_all, at * hidden * rels * hidden)?;
            rec.copy_into(b, bias, at * hidden)?;
        }
    }
    Ok(StepTail {
        graph: layer_w,
        fc_w,
        fc_b,
        layers,
        members: m,
        nodes,
        hidden,
        classes,
    })
}

/// Loop iterations of one invocation: the load, each layer's outputs (each over its node's
/// edges, `max_in` at most, each over H inputs) and the head's, every loop's final test
/// counted.
fn iterations(t: &StepTail, max_in: usize) -> usize {
    let per = |n: usize| n.div_ceil(WG as usize) + 1;
    let nh = t.nodes * t.hidden;
    per(nh) + t.layers * (per(nh) * (max_in * (t.hidden + 1) + 1) + 1) + per(t.classes) * (nh + 1)
}

/// The tail of every row of `feat [members * per_member, N * H]` (rows member-major), each with
/// its member's weights, into `out [per_member, members * C]`: row `m * per_member + t`'s
/// logits at `out[t, m * C ..]`.
pub fn graph_head_step(
    rec: &mut Recorder,
    t: &StepTail,
    feat: &Tensor,
    out: &Tensor,
) -> Result<()> {
    let op = "graph_head_step";
    let nh = t.nodes * t.hidden;
    let [rows, cols] = f32_dims::<2>(op, feat)?;
    if cols != nh || rows % t.members != 0 {
        return Err(Error::shape(
            op,
            format!(
                "'{}' {:?} is not {} members' rows of {nh} values",
                feat.name(),
                feat.shape(),
                t.members
            ),
        ));
    }
    let per_member = rows / t.members;
    expect(op, out, &[per_member, t.members * t.classes])?;
    let (edges, max_in) = t
        .graph
        .as_ref()
        .map_or((0, 0), |(g, _, _)| (g.edge_count, g.max_in));
    within_budget(
        op,
        iterations(t, max_in),
        &format!("a graph of {} nodes of {}", t.nodes, t.hidden),
    )?;
    // `shaders/graph_step.wgsl`'s workgroup array: two copies of a row's nodes, as f32 (the
    // rows, one workgroup each, `Recorder::dispatch` checks against the grid's limit).
    within_workgroup_memory(
        rec.ctx(),
        (2 * nh * 4) as u64,
        &format!(
            "a graph and head over {} nodes of {} (a row's nodes live in workgroup memory)",
            t.nodes, t.hidden
        ),
    )?;
    let rels = t.graph.as_ref().map_or(1, |(g, _, _)| g.relations);
    // A hidden size that is a multiple of 4 (the shipped models') takes 4 outputs an
    // invocation, with the weights as vec4s: on a 2-core software adapter the tail's dispatch
    // took less than half the time (docs/performance.md).
    let (entry, bindings) = match (&t.graph, t.hidden % 4) {
        (None, _) => ("head_step", BINDINGS),
        (Some(_), 0) => ("graph_head_step4", BINDINGS4),
        (Some(_), _) => ("graph_head_step", BINDINGS),
    };
    let spec = KernelSpec::<GraphStepParams>::new(&GRAPH_STEP, entry, bindings)
        .with_u32("WG", WG)
        .with_u32("H", dim(op, t.hidden)?)
        .with_u32("NODES", dim(op, t.nodes)?)
        .with_u32("RELS", dim(op, rels)?)
        .with_u32("LAYERS", dim(op, t.layers)?)
        .with_u32("C", dim(op, t.classes)?);
    let params = GraphStepParams {
        per_member: dim(op, per_member)?,
        members: dim(op, t.members)?,
    };
    let unused = rec.ctx().unused().clone();
    let (w_all, bias, offsets, edge_list) = match &t.graph {
        Some((g, w, b)) => (w, b, g.offsets(), g.edges()),
        None => (&unused, &unused, &unused, &unused),
    };
    let flops = rows * (2 * edges * t.hidden * t.hidden * t.layers + 2 * t.classes * nh);
    let grid = [dim(op, rows)?, 1, 1];
    rec.dispatch(
        &spec,
        &params,
        &[feat, w_all, bias, offsets, edge_list, &t.fc_w, &t.fc_b, out],
        grid,
        flops as u64,
    )
}
