//! The snapshot form of a [`Network`] ([`crate::core::codec`]): name, model,
//! control, traverses, arrival records, the replay list, the solution, the
//! engine setting, relinearization tolerance, revision and time of the
//! last change. Maps are written
//! sorted by key; shared traverses and records come back shared.

use super::{Arrival, Entry, Network, TraverseRecord};
use crate::core::codec::{Decode, DecodeResult, Encode, Reader, Writer, decode_map, encode_map};
use crate::core::dense::LocalLinearization;
use crate::core::relinearization::Relinearization;
use crate::core::solution::Engine;
use chrono::{DateTime, Utc};

impl Encode for Entry {
    fn encode(&self, w: &mut Writer) {
        match self {
            Entry::Constraint(s) => {
                w.u8(0);
                w.str(s);
            }
            Entry::Traverse(id) => {
                w.u8(1);
                w.str(id);
            }
            Entry::Solve => w.u8(2),
        }
    }
}

impl Decode for Entry {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Entry::Constraint(r.get()?)),
            1 => Ok(Entry::Traverse(r.get()?)),
            2 => Ok(Entry::Solve),
            _ => Err(r.invalid("replay entry")),
        }
    }
}

impl Encode for TraverseRecord {
    fn encode(&self, w: &mut Writer) {
        let TraverseRecord {
            revision,
            arrival:
                Arrival {
                    observations,
                    new_stations,
                    innovation,
                },
            local,
            relinearization,
        } = self;
        w.u64(*revision);
        w.put(new_stations);
        w.usize(*observations);
        w.put(innovation);
        let LocalLinearization {
            iterations,
            converged,
        } = local;
        w.usize(*iterations);
        w.u8(u8::from(*converged));
        let Relinearization {
            steps,
            converged,
            first_step_m,
            last_step_m,
        } = relinearization;
        w.usize(*steps);
        w.u8(u8::from(*converged));
        w.f64(*first_step_m);
        w.f64(*last_step_m);
    }
}

/// A flag written as one byte, 0 or 1.
fn flag(r: &mut Reader<'_>) -> DecodeResult<bool> {
    match r.u8()? {
        0 => Ok(false),
        1 => Ok(true),
        _ => Err(r.invalid("flag")),
    }
}

impl Decode for TraverseRecord {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        Ok(TraverseRecord {
            revision: r.get()?,
            // Written in this order (new stations first) since format 1.
            arrival: {
                let new_stations = r.get()?;
                Arrival {
                    observations: r.get()?,
                    new_stations,
                    innovation: r.get()?,
                }
            },
            local: LocalLinearization {
                iterations: r.usize()?,
                converged: flag(r)?,
            },
            relinearization: Relinearization {
                steps: r.usize()?,
                converged: flag(r)?,
                first_step_m: r.f64()?,
                last_step_m: r.f64()?,
            },
        })
    }
}

impl Encode for Engine {
    fn encode(&self, w: &mut Writer) {
        w.u8(match self {
            Engine::Auto => 0,
            Engine::Dense => 1,
            Engine::Blocked => 2,
        });
    }
}

impl Decode for Engine {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        match r.u8()? {
            0 => Ok(Engine::Auto),
            1 => Ok(Engine::Dense),
            2 => Ok(Engine::Blocked),
            _ => Err(r.invalid("engine")),
        }
    }
}

impl Encode for DateTime<Utc> {
    fn encode(&self, w: &mut Writer) {
        w.i64(self.timestamp());
        w.u32(self.timestamp_subsec_nanos());
    }
}

impl Decode for DateTime<Utc> {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let (secs, nanos) = (r.i64()?, r.u32()?);
        DateTime::from_timestamp(secs, nanos).ok_or_else(|| r.invalid("time"))
    }
}

impl Encode for Network {
    fn encode(&self, w: &mut Writer) {
        let Network {
            name,
            model,
            controls,
            traverses,
            records,
            entries,
            solution,
            engine,
            tolerance_m,
            revision,
            updated_at,
        } = self;
        w.str(name);
        // The model is a handful of validated (finite) numbers: its JSON,
        // with serde_json's exact float round trip, is the simplest form.
        w.str(&serde_json::to_string(model).expect("models serialize"));
        w.usize(controls.len());
        for (k, v) in controls {
            w.str(k);
            w.put(v);
        }
        encode_map(w, traverses);
        encode_map(w, records);
        w.put(entries);
        w.put(solution);
        w.put(engine);
        w.f64(*tolerance_m);
        w.u64(*revision);
        w.put(updated_at);
    }
}

impl Decode for Network {
    fn decode(r: &mut Reader<'_>) -> DecodeResult<Self> {
        let name = r.get()?;
        let model = serde_json::from_str(r.str()?).map_err(|_| r.invalid("model"))?;
        let n = r.len(2)?;
        let mut controls = std::collections::BTreeMap::new();
        for _ in 0..n {
            let k: String = r.get()?;
            controls.insert(k, r.get()?);
        }
        Ok(Network {
            name,
            model,
            controls,
            traverses: decode_map(r)?,
            records: decode_map(r)?,
            entries: r.get()?,
            solution: r.get()?,
            engine: r.get()?,
            tolerance_m: r.f64()?,
            revision: r.get()?,
            updated_at: r.get()?,
        })
    }
}
