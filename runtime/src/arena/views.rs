//! Reading the plan: a tensor's span in the work region, the work region as a
//! [`Placement`](planner::Placement) of the model graph, and disjoint typed views of the tensors
//! one op uses.
#![forbid(unsafe_code)]

use super::offsets::Plan;
use crate::planner::{self, disjoint_mut, Tid, MAX_TENSORS, NONE};

impl Plan {
    /// (offset within the work region, elements) of tensor `t`; (0, 0) for [`NONE`].
    pub fn span(&self, t: Tid) -> (usize, usize) {
        if t == NONE {
            (0, 0)
        } else {
            self.spans[t as usize]
        }
    }
    /// The work-region offsets as a [`planner::Placement`] of [`model_graph`] (for checks such
    /// as [`planner::conflict`]).
    ///
    /// [`model_graph`]: super::model_graph
    pub fn placement(&self) -> planner::Placement {
        let mut offsets = [0usize; MAX_TENSORS];
        for (o, s) in offsets.iter_mut().zip(&self.spans) {
            *o = s.0;
        }
        planner::Placement {
            offsets,
            extent: self.work_len,
        }
    }
    /// Disjoint mutable views of tensors `ids` (all alive at one op) in the work region `work`;
    /// [`NONE`] gives an empty slice.
    pub fn bufs<'w, const N: usize>(
        &self,
        work: &'w mut [f32],
        ids: [Tid; N],
    ) -> [&'w mut [f32]; N] {
        disjoint_mut(work, ids.map(|t| self.span(t)))
    }
}
