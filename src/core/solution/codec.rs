//! The snapshot form of a [`Solution`] ([`crate::core::codec`]): the fields of a
//! dense solution (parameters, x, the lower triangle of `Q` with its
//! reserved capacity, v'Pv, n1, n2), then the blocked form as an option.
//! A blocked solution writes its global parameters, estimate and counts in
//! those fields with an empty `Q`, then its blocks; a dense one writes no
//! blocked form. (The bytes are those of the solution before its forms
//! became an enum, when it held an optional blocked form.)

use super::Solution;
use crate::core::blocked::{BlockedSolution, Blocks};
use crate::core::codec::{Decode, DecodeResult, Encode, Reader, Writer};
use crate::core::dense::DenseSolution;
use faer::Mat;

impl Encode for Solution {
    fn encode(&self, w: &mut Writer) {
        match self {
            Solution::Dense(d) => {
                w.put(d);
                w.put(&None::<Blocks>);
            }
            Solution::Blocked(b) => {
                let BlockedSolution {
                    params,
                    x,
                    vtpv,
                    n1,
                    n2,
                    blocks,
                } = b;
                w.put(params);
                w.f64s(x);
                w.lower_triangle(&Mat::zeros(0, 0), 0);
                w.f64(*vtpv);
                w.usize(*n1);
                w.usize(*n2);
                w.u8(1);
                w.put(blocks);
            }
        }
    }
}

impl Decode for Solution {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let d = DenseSolution::decode_fields(r)?;
        let blocks: Option<Blocks> = r.get()?;
        let dense = if blocks.is_some() { 0 } else { d.params.len() };
        if d.x.len() != d.params.len() || d.q.nrows() != dense {
            return Err(r.invalid("solution sizes"));
        }
        Ok(match blocks {
            None => Solution::Dense(d),
            Some(blocks) => Solution::Blocked(BlockedSolution {
                params: d.params,
                x: d.x,
                vtpv: d.vtpv,
                n1: d.n1,
                n2: d.n2,
                blocks: Box::new(blocks),
            }),
        })
    }
}
