//! The snapshot form of [`Blocks`] ([`crate::codec`]): the junction
//! solution (its `Q_JJ` as a lower triangle), the place of every parameter,
//! the junctions' global indices, and every inner station's conditional as
//! it is (the derived cofactor and gain too, so that nothing is recomputed
//! and every float comes back with its bits).

use super::{Blocks, Conditional, Place};
use crate::codec::{Decode, DecodeResult, Encode, Reader, Writer, decode_map, encode_map};

impl Encode for Place {
    fn encode(&self, w: &mut Writer) {
        match *self {
            Place::Junction(a) => {
                w.u8(0);
                w.usize(a);
            }
            Place::Inner { lat, component } => {
                w.u8(1 + component as u8);
                w.usize(lat);
            }
        }
    }
}

impl Decode for Place {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Place::Junction(r.usize()?)),
            t @ 1..=2 => Ok(Place::Inner {
                lat: r.usize()?,
                component: usize::from(t - 1),
            }),
            _ => Err(r.invalid("place")),
        }
    }
}

impl Encode for Conditional {
    fn encode(&self, w: &mut Writer) {
        let Conditional {
            info,
            cof,
            coupling,
            gain,
        } = self;
        w.put(info);
        w.put(cof);
        w.put(coupling);
        w.put(gain);
    }
}

impl Decode for Conditional {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(Conditional {
            info: r.get()?,
            cof: r.get()?,
            coupling: r.get()?,
            gain: r.get()?,
        })
    }
}

impl Encode for Blocks {
    fn encode(&self, w: &mut Writer) {
        let Blocks {
            junctions,
            place,
            global_of,
            inner,
        } = self;
        w.put(junctions);
        w.put(place);
        w.put(global_of);
        encode_map(w, inner);
    }
}

impl Decode for Blocks {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let b = Blocks {
            junctions: r.get()?,
            place: r.get()?,
            global_of: r.get()?,
            inner: decode_map(r)?,
        };
        // Every index the read paths follow stays inside what was decoded,
        // so that a consistent-looking but wrong snapshot cannot panic later.
        let nj = b.junctions.params.len();
        let ok_place = b.place.iter().all(|p| match *p {
            Place::Junction(a) => a < nj,
            Place::Inner { lat, .. } => b.inner.contains_key(&lat),
        });
        let ok_inner = b.inner.values().all(|c| {
            c.coupling.len() == c.gain.len()
                && c.coupling.iter().chain(&c.gain).all(|&(k, _)| k < nj)
        });
        if b.global_of.len() != nj
            || b.global_of.iter().any(|&g| g >= b.place.len())
            || !ok_place
            || !ok_inner
        {
            return Err(r.invalid("blocked form"));
        }
        Ok(b)
    }
}
