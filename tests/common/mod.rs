//! Helpers shared by the learning core's integration tests.

use sssmnet::Model;
use tch::Tensor;

/// A copy of every variable of `m`, in name order: a snapshot to compare weights with.
pub fn weights(m: &Model) -> Vec<Tensor> {
    let mut v: Vec<_> = m.vs.variables().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v.into_iter().map(|(_, t)| t.copy()).collect()
}
