//! The snapshot form of a [`Solution`] ([`crate::codec`]): parameters, x in
//! bulk, the lower triangle of `Q` column by column (the only part kept
//! current) with its reserved capacity, v'Pv, n1, n2 and the blocked form
//! if the solution keeps one.

use super::Solution;
use crate::codec::{Decode, DecodeResult, Encode, Reader, Writer};

impl Encode for Solution {
    fn encode(&self, w: &mut Writer) {
        let Solution {
            params,
            x,
            q,
            capacity,
            vtpv,
            n1,
            n2,
            blocks,
        } = self;
        w.put(params);
        w.f64s(x);
        w.lower_triangle(q, *capacity);
        w.f64(*vtpv);
        w.usize(*n1);
        w.usize(*n2);
        w.put(blocks);
    }
}

impl Decode for Solution {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let params: crate::params::ParameterSet = r.get()?;
        let x = r.f64s()?;
        let (q, capacity) = r.lower_triangle()?;
        let s = Solution {
            params,
            x,
            q,
            capacity,
            vtpv: r.f64()?,
            n1: r.usize()?,
            n2: r.usize()?,
            blocks: r.get()?,
        };
        let dense = if s.blocks.is_some() {
            0
        } else {
            s.params.len()
        };
        if s.x.len() != s.params.len() || s.q.nrows() != dense {
            return Err(r.invalid("solution sizes"));
        }
        Ok(s)
    }
}
