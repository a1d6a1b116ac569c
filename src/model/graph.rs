//! The relational graph network: the graph of each variant (video 0, left arm 1, right arm 2)
//! and its layers, each relation's weight built from the bases on the GPU at load.

use crate::config::{ModelConfig, Variant};
use crate::error::Result;
use crate::gpu::{BufferPool, Recorder, Tensor};
use crate::kernels::rgcn::{self, Edge, GraphBuffers, RelGraph};
use crate::model::load::TensorLoader;

/// The graph of a variant (docs/model.md), `None` for the variants without one.
pub fn variant_graph(v: Variant) -> Option<RelGraph> {
    let mrg = RelGraph::mrg_net();
    match v {
        Variant::MrgNet => Some(mrg),
        // GCN-KV: the same six edges, all in one relation (a plain GCN).
        Variant::GcnKv => {
            let edges = mrg.edges().iter().map(|e| Edge { rel: 0, ..*e }).collect();
            Some(RelGraph::new(mrg.nodes(), 1, edges).expect("valid graph"))
        }
        _ => None,
    }
}

struct Layer {
    /// `[hidden, relations * hidden]`, every relation's weight side by side.
    w_all: Tensor,
    bias: Tensor,
}

pub(crate) struct Graph {
    buffers: GraphBuffers,
    layers: Vec<Layer>,
}

impl Graph {
    /// `gcn.{l}.{bases,coeff,bias}` for every layer; `None` for a variant without a graph.
    pub fn load(l: &TensorLoader, cfg: &ModelConfig) -> Result<Option<Graph>> {
        let Some(graph) = variant_graph(cfg.variant) else {
            return Ok(None);
        };
        let (ctx, h, r) = (l.ctx, cfg.hidden, graph.relations());
        let mut rec = Recorder::new(ctx);
        let mut layers = Vec::new();
        for i in 0..cfg.gcn_layers {
            let p = |n: &str| format!("gcn.{i}.{n}");
            let w_all = ctx.zeros(&p("w_all"), &[h, r * h])?;
            let bases = l.upload(&p("bases"), &[cfg.num_bases, h, h])?;
            let coeff = l.upload(&p("coeff"), &[r, cfg.num_bases])?;
            rgcn::rgcn_basis(&mut rec, &bases, &coeff, &w_all)?;
            layers.push(Layer {
                w_all,
                bias: l.upload(&p("bias"), &[h])?,
            });
        }
        rec.submit()?;
        Ok(Some(Graph {
            buffers: graph.upload(ctx)?,
            layers,
        }))
    }

    /// Nodes per time step.
    pub fn nodes(&self) -> usize {
        self.buffers.nodes
    }

    /// The graph on the device, as the stream's tail reads it.
    pub(crate) fn buffers(&self) -> &GraphBuffers {
        &self.buffers
    }

    /// Each layer's `w_all [hidden, relations * hidden]` and bias `[hidden]`.
    pub(crate) fn layers(&self) -> Vec<(&Tensor, &Tensor)> {
        self.layers.iter().map(|l| (&l.w_all, &l.bias)).collect()
    }

    /// Every layer (ReLU after each) on the node features `[T, nodes * hidden]` -> the same
    /// shape; `keep` gets each layer's output as `gcn<i>`.
    pub fn encode(
        &self,
        rec: &mut Recorder,
        pool: &mut BufferPool,
        feat: &Tensor,
        keep: &mut Vec<(String, Tensor)>,
    ) -> Result<Tensor> {
        let ctx = rec.ctx();
        let n = self.nodes();
        let [t, nh] = feat.dims::<2>("graph")?;
        let h = nh / n;
        let mut cur = feat.reshaped(&[t, n, h])?;
        for (i, layer) in self.layers.iter().enumerate() {
            let rels = self.buffers.relations;
            let msgs = pool.lease(ctx, "gcn.messages", &[n * t, rels * h])?;
            let name = format!("gcn{i}");
            let out = pool.lease(ctx, &name, &[t, n, h])?;
            let bias = Some(&layer.bias);
            rgcn::rgcn_layer(
                rec,
                &self.buffers,
                &cur,
                &layer.w_all,
                bias,
                true,
                &msgs,
                &out,
            )?;
            keep.push((name, out.clone()));
            cur = out;
        }
        cur.reshaped(&[t, n * h])
    }
}
