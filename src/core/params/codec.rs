//! The snapshot form of a [`ParameterSet`] ([`crate::core::codec`]): X0 in bulk,
//! each key once (a station's or traverse's id only where it changes, so
//! the decoded keys share one `Arc<str>` per id as the live ones do), and
//! the order of entry as indices. The two id maps follow from the keys.

use super::{Component, IdMap, ParamKey, ParameterSet, SystemParameter};
use crate::core::codec::{Decode, DecodeResult, Encode, Reader, Writer};
use std::sync::Arc;

/// Tag of a key: 0 latitude, 1 longitude, 2 + offset a system parameter;
/// 8 is added when the id is the previous key's.
const SAME_ID: u8 = 8;

fn tag(key: &ParamKey) -> (u8, &Arc<str>) {
    match key {
        ParamKey::Station(id, Component::Lat) => (0, id),
        ParamKey::Station(id, Component::Lon) => (1, id),
        ParamKey::System(id, p) => (2 + p.offset() as u8, id),
    }
}

impl Encode for ParameterSet {
    fn encode(&self, w: &mut Writer) {
        let ParameterSet {
            x0,
            keys,
            stations: _,
            traverses: _,
            station_order,
            traverse_order,
        } = self;
        w.f64s(x0);
        let mut last: Option<&Arc<str>> = None;
        for key in keys {
            let (t, id) = tag(key);
            if last.is_some_and(|l| Arc::ptr_eq(l, id) || l == id) {
                w.u8(t + SAME_ID);
            } else {
                w.u8(t);
                w.str(id);
            }
            last = Some(id);
        }
        let index_of = |ids: &[Arc<str>], map: &IdMap, w: &mut Writer| {
            w.usize(ids.len());
            for id in ids {
                w.usize(map[id]);
            }
        };
        index_of(station_order, &self.stations, w);
        index_of(traverse_order, &self.traverses, w);
    }
}

impl Decode for ParameterSet {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let x0 = r.f64s()?;
        let mut keys = Vec::with_capacity(x0.len());
        let mut stations = IdMap::default();
        let mut traverses = IdMap::default();
        let mut last: Option<Arc<str>> = None;
        for i in 0..x0.len() {
            let t = r.u8()?;
            let id = if t >= SAME_ID {
                last.clone().ok_or_else(|| r.invalid("parameter key"))?
            } else {
                Arc::from(r.str()?)
            };
            let key = match t % SAME_ID {
                0 => {
                    if stations.insert(id.clone(), i).is_some() {
                        return Err(r.invalid("duplicate station"));
                    }
                    ParamKey::Station(id.clone(), Component::Lat)
                }
                1 => ParamKey::Station(id.clone(), Component::Lon),
                k @ 2..=6 => {
                    let p = SystemParameter::ALL[usize::from(k - 2)];
                    if p.offset() == 0 && traverses.insert(id.clone(), i).is_some() {
                        return Err(r.invalid("duplicate traverse"));
                    }
                    ParamKey::System(id.clone(), p)
                }
                _ => return Err(r.invalid("parameter key")),
            };
            keys.push(key);
            last = Some(id);
        }
        let order = |r: &mut Reader<'_>, map: &IdMap, first: fn(&ParamKey) -> bool| {
            let n = r.len(8)?;
            (0..n)
                .map(|_| {
                    let i = r.usize()?;
                    match keys.get(i) {
                        Some(k @ (ParamKey::Station(id, _) | ParamKey::System(id, _)))
                            if first(k) && map.get(id) == Some(&i) =>
                        {
                            Ok(id.clone())
                        }
                        _ => Err(r.invalid("order of entry")),
                    }
                })
                .collect::<DecodeResult<Vec<_>>>()
        };
        let station_order = order(r, &stations, |k| {
            matches!(k, ParamKey::Station(_, Component::Lat))
        })?;
        let traverse_order = order(
            r,
            &traverses,
            |k| matches!(k, ParamKey::System(_, p) if p.offset() == 0),
        )?;
        Ok(ParameterSet {
            x0,
            keys,
            stations,
            traverses,
            station_order,
            traverse_order,
        })
    }
}
