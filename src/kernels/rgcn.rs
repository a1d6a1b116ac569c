//! Relational graph convolution with basis decomposition (`shaders/rgcn.wgsl`) over a batch of
//! small graphs that share one structure. The graph is data ([`RelGraph`]); MRG-Net's is
//! [`RelGraph::mrg_net`].

use super::{dim, expect, f32_dims, matmul, within_budget, ELEMENTWISE_WG, RGCN};
use crate::error::{Error, Result};
use crate::gpu::recorder::{grid_1d, groups};
use crate::gpu::{Binding, Context, KernelSpec, Recorder, Tensor};

crate::kernel_params! {
    /// `shaders/rgcn.wgsl`'s parameters: the basis entry reads `relations`, `bases`, `fin` and
    /// `fout`; the aggregate entry `graphs`, `nodes`, `relations` and `fout`.
    pub struct RgcnParams { graphs, nodes, relations, bases, fin, fout }
}

const BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (3, Binding::Read),
    (4, Binding::Read),
    (5, Binding::ReadWrite),
];
const BASIS_BINDINGS: &[(u32, Binding)] = &[
    (1, Binding::Read),
    (2, Binding::Read),
    (5, Binding::ReadWrite),
];

/// A directed, typed edge: messages flow from `src` to `dst` through relation `rel`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edge {
    pub src: usize,
    pub dst: usize,
    pub rel: usize,
}

/// A relational graph: nodes `0..nodes`, relations `0..relations`, typed directed edges. Its
/// fields are private so that every graph is one [`RelGraph::new`] has checked: an edge outside
/// the nodes would index past the CSR offsets ([`RelGraph::upload`]) and the node features.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RelGraph {
    nodes: usize,
    relations: usize,
    edges: Vec<Edge>,
}

impl RelGraph {
    /// Check every edge names an existing node and relation, and there are no duplicates
    /// (a duplicate would double a message silently).
    pub fn new(nodes: usize, relations: usize, edges: Vec<Edge>) -> Result<Self> {
        for (n, e) in edges.iter().enumerate() {
            if e.src >= nodes || e.dst >= nodes || e.rel >= relations {
                return Err(Error::shape(
                    "graph",
                    format!("edge {n} {e:?} is outside {nodes} nodes and {relations} relations"),
                ));
            }
            if edges[..n].contains(e) {
                return Err(Error::shape(
                    "graph",
                    format!("edge {n} {e:?} is listed twice"),
                ));
            }
        }
        Ok(RelGraph {
            nodes,
            relations,
            edges,
        })
    }

    pub fn nodes(&self) -> usize {
        self.nodes
    }

    pub fn relations(&self) -> usize {
        self.relations
    }

    pub fn edges(&self) -> &[Edge] {
        &self.edges
    }

    /// MRG-Net's graph per time step: node 0 video, 1 left arm, 2 right arm; relation 0
    /// vision-to-motion (video->left, video->right), 1 motion-to-vision (left->video,
    /// right->video), 2 in-between motions (left->right, right->left). No self-loops.
    pub fn mrg_net() -> Self {
        let e = |src, dst, rel| Edge { src, dst, rel };
        RelGraph::new(
            3,
            3,
            vec![
                e(0, 1, 0),
                e(0, 2, 0),
                e(1, 0, 1),
                e(2, 0, 1),
                e(1, 2, 2),
                e(2, 1, 2),
            ],
        )
        .expect("a valid graph")
    }

    /// `c_{i,r} = 1 / |N_i^r|` for each edge, in edge order.
    pub fn norms(&self) -> Vec<f32> {
        self.edges
            .iter()
            .map(|e| {
                let n = self
                    .edges
                    .iter()
                    .filter(|o| o.dst == e.dst && o.rel == e.rel)
                    .count();
                1.0 / n as f32
            })
            .collect()
    }

    /// The graph on the GPU: edges sorted by destination (CSR offsets) with their norms.
    pub fn upload(&self, ctx: &Context) -> Result<GraphBuffers> {
        let norms = self.norms();
        let mut order: Vec<usize> = (0..self.edges.len()).collect();
        order.sort_by_key(|&i| self.edges[i].dst);
        let mut offsets = vec![0u32; self.nodes + 1];
        for e in &self.edges {
            offsets[e.dst + 1] += 1;
        }
        for i in 0..self.nodes {
            offsets[i + 1] += offsets[i];
        }
        let mut packed = Vec::with_capacity(3 * order.len().max(1));
        for &i in &order {
            let e = self.edges[i];
            packed.extend([e.src as u32, e.rel as u32, norms[i].to_bits()]);
        }
        // A graph without edges still needs a non-empty buffer to bind.
        if packed.is_empty() {
            packed.extend([0, 0, 0]);
        }
        Ok(GraphBuffers {
            nodes: self.nodes,
            edge_count: self.edges.len(),
            relations: self.relations,
            max_in: offsets
                .windows(2)
                .map(|w| (w[1] - w[0]) as usize)
                .max()
                .unwrap_or(0),
            offsets: ctx.upload_u32("graph.offsets", &[offsets.len()], &offsets)?,
            edges: ctx.upload_u32("graph.edges", &[packed.len()], &packed)?,
        })
    }
}

/// A [`RelGraph`] uploaded for [`rgcn_layer`].
#[derive(Debug, Clone)]
pub struct GraphBuffers {
    pub(crate) nodes: usize,
    pub(crate) edge_count: usize,
    pub(crate) relations: usize,
    /// The most edges into one node.
    pub(crate) max_in: usize,
    offsets: Tensor,
    edges: Tensor,
}

impl GraphBuffers {
    /// CSR offsets of the edges by destination, `[nodes + 1]`.
    pub(crate) fn offsets(&self) -> &Tensor {
        &self.offsets
    }

    /// The edges by destination, `[E, 3]`: source, relation, and the norm's bits.
    pub(crate) fn edges(&self) -> &Tensor {
        &self.edges
    }
}

/// Build every relation's weight from the bases: `bases [B, F_in, F_out]`, `coeff [R, B]` ->
/// `out [F_in, R * F_out]` with `out[k, r*F_out + o] = W_r[k, o] = sum_b coeff[r, b] bases[b, k, o]`.
pub fn rgcn_basis(rec: &mut Recorder, bases: &Tensor, coeff: &Tensor, out: &Tensor) -> Result<()> {
    let op = "rgcn_basis";
    let [nb, fin, fout] = f32_dims::<3>(op, bases)?;
    let [r, cb] = f32_dims::<2>(op, coeff)?;
    if cb != nb {
        return Err(Error::shape(
            op,
            format!(
                "coefficients '{}' {:?} do not match {nb} bases",
                coeff.name(),
                coeff.shape()
            ),
        ));
    }
    expect(op, out, &[fin, r * fout])?;
    within_budget(op, nb + 1, &format!("a weight composed of {nb} bases"))?;
    let spec = KernelSpec::<RgcnParams>::new(&RGCN, "basis", BASIS_BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG)
        .with_bool("HAS_BIAS", false)
        .with_bool("RELU", false);
    let params = RgcnParams {
        relations: dim(op, r)?,
        bases: dim(op, nb)?,
        fin: dim(op, fin)?,
        fout: dim(op, fout)?,
        ..Default::default()
    };
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    rec.dispatch(
        &spec,
        &params,
        &[bases, coeff, out],
        grid,
        2 * (out.len() * nb) as u64,
    )
}

/// One layer on `x [G, N, F_in]` (G graphs of N nodes) with relation weights
/// `w_all [F_in, R * F_out]` from [`rgcn_basis`]:
/// `out[g, i] = relu?(bias + sum_r sum_{j in N_i^r} h_j W_r / |N_i^r|)`, no self-loop.
/// `messages [G * N, R * F_out]` is scratch.
pub fn rgcn_layer(
    rec: &mut Recorder,
    graph: &GraphBuffers,
    x: &Tensor,
    w_all: &Tensor,
    bias: Option<&Tensor>,
    relu: bool,
    messages: &Tensor,
    out: &Tensor,
) -> Result<()> {
    let op = "rgcn_layer";
    let [g, n, fin] = f32_dims::<3>(op, x)?;
    if n != graph.nodes {
        return Err(Error::shape(
            op,
            format!(
                "input '{}' has {n} nodes per graph, the graph has {}",
                x.name(),
                graph.nodes
            ),
        ));
    }
    let [wk, rf] = f32_dims::<2>(op, w_all)?;
    if wk != fin || rf % graph.relations != 0 {
        return Err(Error::shape(
            op,
            format!(
                "weights '{}' {:?} do not fit {fin} input features and {} relations",
                w_all.name(),
                w_all.shape(),
                graph.relations
            ),
        ));
    }
    let fout = rf / graph.relations;
    if let Some(b) = bias {
        expect(op, b, &[fout])?;
    }
    expect(op, messages, &[g * n, rf])?;
    expect(op, out, &[g, n, fout])?;
    matmul::matmul(
        rec,
        &x.reshaped(&[g * n, fin])?,
        w_all,
        None,
        false,
        messages,
    )?;
    let spec = KernelSpec::<RgcnParams>::new(&RGCN, "aggregate", BINDINGS)
        .with_u32("WG", ELEMENTWISE_WG)
        .with_bool("HAS_BIAS", bias.is_some())
        .with_bool("RELU", relu);
    let unused = rec.ctx().unused().clone();
    let params = RgcnParams {
        graphs: dim(op, g)?,
        nodes: dim(op, n)?,
        relations: dim(op, graph.relations)?,
        fout: dim(op, fout)?,
        ..Default::default()
    };
    let grid = grid_1d(rec.ctx(), groups(out.len(), ELEMENTWISE_WG))?;
    let flops = (2 * g * fout * graph.edge_count) as u64;
    rec.dispatch(
        &spec,
        &params,
        &[
            messages,
            bias.unwrap_or(&unused),
            &graph.offsets,
            &graph.edges,
            out,
        ],
        grid,
        flops,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn graphs_with_bad_edges_are_refused() {
        let e = |src, dst, rel| Edge { src, dst, rel };
        let err = |edges| RelGraph::new(3, 2, edges).unwrap_err().to_string();
        for (bad, want) in [
            (
                e(0, 3, 0),
                "edge 1 Edge { src: 0, dst: 3, rel: 0 } is outside 3 nodes and 2 relations",
            ),
            (
                e(3, 0, 0),
                "edge 1 Edge { src: 3, dst: 0, rel: 0 } is outside 3 nodes and 2 relations",
            ),
            (
                e(0, 1, 2),
                "edge 1 Edge { src: 0, dst: 1, rel: 2 } is outside 3 nodes and 2 relations",
            ),
            (
                e(1, 2, 1),
                "edge 1 Edge { src: 1, dst: 2, rel: 1 } is listed twice",
            ),
        ] {
            let msg = err(vec![e(1, 2, 1), bad]);
            assert!(msg.contains(want), "{msg}");
        }
        let g = RelGraph::new(3, 2, vec![e(0, 1, 0), e(2, 1, 0), e(1, 0, 1)]).unwrap();
        assert_eq!((g.nodes(), g.relations(), g.edges().len()), (3, 2, 3));
        // Two edges into node 1 through relation 0 share the message: half each.
        assert_eq!(g.norms(), vec![0.5, 0.5, 1.0]);
        assert_eq!(RelGraph::mrg_net().edges().len(), 6);
    }
}
