//! The snapshot form of a [`Solution`] ([`crate::core::codec`]): the fields of a
//! dense solution (parameters, x, the lower triangle of `Q` with its
//! reserved capacity, v'Pv, n1, n2), then the blocked form as an option.
//! A blocked solution writes its global parameters, estimate and counts in
//! those fields with an empty `Q`, then its blocks; a dense one writes no
//! blocked form. (Those bytes are those of the solution before its forms
//! became an enum, when it held an optional blocked form.) Then each
//! traverse's linearization point, by id in order (snapshot format 3).

use super::{Form, Solution};
use crate::core::blocked::{BlockedSolution, Blocks};
use crate::core::codec::{Decode, DecodeResult, Encode, Reader, Writer};
use crate::core::dense::DenseSolution;
use crate::core::linearization::{Linearizations, Linearized};
use faer::Mat;

impl Encode for Solution {
    fn encode(&self, w: &mut Writer) {
        match &self.form {
            Form::Dense(d) => {
                w.put(d);
                w.put(&None::<Blocks>);
            }
            Form::Blocked(b) => {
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
        w.put(&self.linearized);
    }
}

impl Decode for Solution {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let mut d = DenseSolution::decode_fields(r)?;
        let blocks: Option<Blocks> = r.get()?;
        let dense = if blocks.is_some() { 0 } else { d.params.len() };
        if d.x.len() != d.params.len() || d.q.nrows() != dense {
            return Err(r.invalid("solution sizes"));
        }
        let form = match blocks {
            None => Form::Dense(d),
            Some(blocks) => Form::Blocked(BlockedSolution {
                params: std::mem::take(&mut d.params),
                x: std::mem::take(&mut d.x),
                vtpv: d.vtpv,
                n1: d.n1,
                n2: d.n2,
                blocks: Box::new(blocks),
            }),
        };
        let linearized = r.get()?;
        Ok(Solution {
            form,
            epoch: super::new_epoch(),
            linearized,
        })
    }
}

impl Encode for Linearizations {
    fn encode(&self, w: &mut Writer) {
        w.usize(self.points.len());
        for (id, entry) in &self.points {
            w.str(id);
            w.f64s(&entry.values);
        }
    }
}

impl Decode for Linearizations {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        // An entry is at least a length and an empty slice's length.
        let n = r.len(16)?;
        let mut points = std::collections::BTreeMap::new();
        for _ in 0..n {
            let id = r.str()?.to_owned();
            let values = r.f64s()?;
            let entry = Linearized::new(values.into());
            if points.insert(id, entry.into()).is_some() {
                return Err(r.invalid("linearization points"));
            }
        }
        Ok(Linearizations { points })
    }
}
