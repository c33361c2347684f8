//! The snapshot form of a [`DenseSolution`] ([`crate::core::codec`]): parameters,
//! x in bulk, the lower triangle of `Q` column by column (the only part kept
//! current) with its reserved capacity, v'Pv, n1 and n2.

use super::DenseSolution;
use crate::core::codec::{Decode, DecodeResult, Encode, Reader, Writer};

impl Encode for DenseSolution {
    fn encode(&self, w: &mut Writer) {
        let DenseSolution {
            params,
            x,
            q,
            capacity,
            vtpv,
            n1,
            n2,
        } = self;
        w.put(params);
        w.f64s(x);
        w.lower_triangle(q, *capacity);
        w.f64(*vtpv);
        w.usize(*n1);
        w.usize(*n2);
    }
}

impl DenseSolution {
    /// The fields as [`Encode`] writes them, their sizes unchecked: a
    /// blocked solution writes the same fields with an empty `Q`
    /// ([`crate::core::solution`]'s codec).
    pub(crate) fn decode_fields(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let params: crate::core::params::ParameterSet = r.get()?;
        let x = r.f64s()?;
        let (q, capacity) = r.lower_triangle()?;
        Ok(DenseSolution {
            params,
            x,
            q,
            capacity,
            vtpv: r.f64()?,
            n1: r.usize()?,
            n2: r.usize()?,
        })
    }
}

impl Decode for DenseSolution {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let s = Self::decode_fields(r)?;
        if s.x.len() != s.params.len() || s.q.nrows() != s.params.len() {
            return Err(r.invalid("solution sizes"));
        }
        Ok(s)
    }
}
