//! The snapshot form of [`Blocks`] ([`crate::core::codec`]): the junction
//! solution (its `Q_JJ` as a lower triangle) followed by a zero byte (the
//! blocked form it has not: the junctions were written as a solution of
//! their own before the forms became an enum), the place of every parameter,
//! the junctions' global indices, and every group's conditional as it is
//! (the derived cofactor and gain too, so that nothing is recomputed and
//! every float comes back with its bits).

use super::{Blocks, Group, Place};
use crate::core::codec::{Decode, DecodeResult, Encode, Reader, Writer, decode_map, encode_map};

impl Encode for Place {
    fn encode(&self, w: &mut Writer) {
        match *self {
            Place::Junction(a) => {
                w.u8(0);
                w.usize(a);
            }
            Place::Inner { group, local } => {
                w.u8(1);
                w.usize(group);
                w.usize(local);
            }
        }
    }
}

impl Decode for Place {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Place::Junction(r.usize()?)),
            1 => Ok(Place::Inner {
                group: r.usize()?,
                local: r.usize()?,
            }),
            _ => Err(r.invalid("place")),
        }
    }
}

impl Encode for Group {
    fn encode(&self, w: &mut Writer) {
        let Group {
            stations,
            info,
            cof,
            cols,
            coupling,
            gain,
        } = self;
        w.put(stations);
        w.f64s(info);
        w.f64s(cof);
        w.put(cols);
        w.f64s(coupling);
        w.f64s(gain);
    }
}

impl Decode for Group {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let g = Group {
            stations: r.get()?,
            info: r.f64s()?,
            cof: r.f64s()?,
            cols: r.get()?,
            coupling: r.f64s()?,
            gain: r.f64s()?,
        };
        let k = 2 * g.stations.len();
        let nc = g.cols.len();
        if k == 0
            || !g.stations.windows(2).all(|w| w[0] < w[1])
            || g.info.len() != k * k
            || g.cof.len() != k * k
            || g.coupling.len() != k * nc
            || g.gain.len() != k * nc
        {
            return Err(r.invalid("group"));
        }
        Ok(g)
    }
}

impl Encode for Blocks {
    fn encode(&self, w: &mut Writer) {
        let Blocks {
            junctions,
            place,
            global_of,
            groups,
        } = self;
        w.put(junctions);
        w.u8(0);
        w.put(place);
        w.put(global_of);
        encode_map(w, &**groups);
    }
}

impl Decode for Blocks {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let junctions = r.get()?;
        if r.u8()? != 0 {
            return Err(r.invalid("blocked junctions"));
        }
        let b = Blocks {
            junctions,
            place: r.get()?,
            global_of: r.get()?,
            groups: decode_map::<_, _, foldhash::fast::RandomState>(r)?.into(),
        };
        // Every index the read paths follow stays inside what was decoded,
        // so that a consistent-looking but wrong snapshot cannot panic later:
        // each place names a group that holds it there, and each group's
        // stations are placed in it.
        let nj = b.junctions.params.len();
        let ok_place = b.place.iter().enumerate().all(|(i, p)| match *p {
            Place::Junction(a) => a < nj,
            Place::Inner { group, local } => b
                .groups
                .get(&group)
                .is_some_and(|g| local < g.k() && g.global(local) == i),
        });
        let ok_groups = b.groups.iter().all(|(&key, g)| {
            g.key() == key
                && g.cols.iter().all(|&k| k < nj)
                && (0..g.k()).all(|a| {
                    b.place.get(g.global(a))
                        == Some(&Place::Inner {
                            group: key,
                            local: a,
                        })
                })
        });
        if b.global_of.len() != nj
            || b.global_of.iter().any(|&g| g >= b.place.len())
            || !ok_place
            || !ok_groups
        {
            return Err(r.invalid("blocked form"));
        }
        Ok(b)
    }
}
