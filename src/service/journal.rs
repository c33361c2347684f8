//! What changes a served network and what was answered: the kinds of
//! journal entry, and [`TraverseAccepted`], the one shape of "what a posted
//! traverse did" that the wire, the journal, the snapshots and the log all
//! use. Its observations, new stations and innovation are the engine
//! record's [`Arrival`], shared with the traverse list
//! (`docs/architecture.md`, "Five shapes of a traverse").
//!
//! This is the domain's vocabulary, below both [`crate::service::served`] (which
//! applies entries) and [`crate::service::store`] (which persists them): it imports
//! the model and the engine's reports, never SQLite or HTTP.
//!
//! # The JSON of an answer
//! An accepted traverse's answer lists its keys in alphabetical order at
//! every level, nested objects included. It always has: the first versions
//! built it as a `serde_json::Value` (whose maps are sorted), answered it so
//! and stored it so in journals and snapshots. [`TraverseAccepted`] keeps
//! those bytes exactly (`tests/suite/stored_data.rs` holds it to a store of
//! that version), while everything in Rust reads it by field.

use crate::analysis::views::Quality;
use crate::core::dense::LocalLinearization;
use crate::core::relinearization::Relinearization;
use crate::core::survey::{ControlInput, Traverse, TraverseInput};
use crate::network::{Arrival, TraverseRecord};
use serde::{Deserialize, Serialize, Serializer};

/// One accepted change of a network, as journaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[expect(
    clippy::large_enum_variant,
    reason = "entries are built one per write and replayed from one network's journal at a time; the few hundred bytes an answer adds inline are nothing beside the traverse's points each entry holds on the heap, and a Box would show in every constructor"
)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum JournalEntry {
    /// A control record was put.
    PutControl {
        /// Station id.
        station: String,
        /// The record.
        control: ControlInput,
    },
    /// A control record was removed.
    DeleteControl {
        /// Station id.
        station: String,
    },
    /// A traverse was accepted.
    AddTraverse {
        /// The body as posted (for idempotent re-posts).
        input: TraverseInput,
        /// The validated traverse with direction and origin resolved.
        traverse: Traverse,
        /// The answer given when it was accepted.
        result: TraverseAccepted,
    },
    /// A traverse was removed.
    DeleteTraverse {
        /// Traverse id.
        id: String,
    },
    /// The network was re-solved.
    Solve,
}

/// A journal row: the entry and when it was accepted.
#[derive(Debug, Clone, PartialEq)]
pub struct JournalRow {
    /// Sequence number within the network.
    pub seq: i64,
    /// RFC 3339 time of acceptance.
    pub at: String,
    /// The change.
    pub entry: JournalEntry,
}

/// The answer to an accepted traverse (API.md, `POST .../traverses`): the
/// 201, the 200 of an identical re-post, the journal's record of it and
/// the fields of the "traverse ingested" log line.
///
/// Its JSON has its keys in alphabetical order at every level (module
/// docs); deserializing reads any order.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TraverseAccepted {
    /// Network name.
    pub network: String,
    /// Revision after the traverse.
    pub revision: u64,
    /// Traverse id.
    pub traverse: String,
    /// Its observations, the stations that entered the solution with it
    /// and its innovation test: the record's [`Arrival`], flattened.
    #[serde(flatten)]
    pub arrival: Arrival,
    /// Quality after it.
    pub quality: Quality,
    /// How it was linearized (DESIGN.md 5a). `None` only in answers stored
    /// before the field existed, which are served back without it, as they
    /// were first given.
    #[serde(default)]
    pub linearization: Option<Linearization>,
}

/// How an accepted traverse was linearized (DESIGN.md 5a).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Linearization {
    /// Its own re-linearization at its local solution, before the update.
    pub traverse: LocalLinearization,
    /// The network's relinearization after the update.
    pub network: Relinearization,
}

impl TraverseAccepted {
    /// The answer to traverse `id`, accepted into network `network` at
    /// `revision` as the engine's `record` says, with the `quality` after it.
    pub fn new(
        network: &str,
        revision: u64,
        id: &str,
        record: &TraverseRecord,
        quality: Quality,
    ) -> Self {
        Self {
            network: network.into(),
            revision,
            traverse: id.into(),
            arrival: record.arrival.clone(),
            quality,
            linearization: Some(Linearization {
                traverse: record.local,
                network: record.relinearization,
            }),
        }
    }
}

/// The fields of a [`TraverseAccepted`] in declaration order: what the
/// derived serialization would write, before the keys are sorted.
#[derive(Serialize)]
struct AcceptedFields<'a> {
    network: &'a str,
    revision: u64,
    traverse: &'a str,
    #[serde(flatten)]
    arrival: &'a Arrival,
    quality: &'a Quality,
    #[serde(skip_serializing_if = "Option::is_none")]
    linearization: &'a Option<Linearization>,
}

impl Serialize for TraverseAccepted {
    /// Keys in alphabetical order at every level ([`sorted_keys`]).
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        // Destructured without `..`, so a new field cannot be forgotten here.
        let Self {
            network,
            revision,
            traverse,
            arrival,
            quality,
            linearization,
        } = self;
        let fields = AcceptedFields {
            network,
            revision: *revision,
            traverse,
            arrival,
            quality,
            linearization,
        };
        sorted_keys(&fields, serializer)
    }
}

/// Serializes `value` with the keys of every object, nested ones included,
/// in alphabetical order: through a `serde_json::Value`, whose maps are
/// sorted (the crate does not enable serde_json's `preserve_order`; the
/// tests below fail if something does). For the answers that were first
/// written as `json!` values and must keep those bytes.
pub fn sorted_keys<T: Serialize, S: Serializer>(
    value: &T,
    serializer: S,
) -> Result<S::Ok, S::Error> {
    serde_json::to_value(value)
        .map_err(serde::ser::Error::custom)?
        .serialize(serializer)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::stats::Innovation;

    /// Whether every object in the JSON `text` has its keys in alphabetical
    /// order (read from the text: a parsed `Value` would sort them anyway).
    fn keys_sorted(text: &str) -> bool {
        // Per open container: whether it is an object, and its last key.
        let mut stack: Vec<(bool, Option<String>)> = Vec::new();
        let mut expect_key = false;
        let mut chars = text.chars();
        while let Some(c) = chars.next() {
            match c {
                '{' => {
                    stack.push((true, None));
                    expect_key = true;
                }
                '[' => {
                    stack.push((false, None));
                    expect_key = false;
                }
                '}' | ']' => {
                    stack.pop();
                    expect_key = false;
                }
                ',' => expect_key = stack.last().is_some_and(|(object, _)| *object),
                '"' => {
                    let mut s = String::new();
                    while let Some(d) = chars.next() {
                        match d {
                            '\\' => {
                                s.push(d);
                                s.extend(chars.next());
                            }
                            '"' => break,
                            _ => s.push(d),
                        }
                    }
                    if expect_key {
                        let (_, last) = stack.last_mut().expect("a key is in an object");
                        if last.as_ref().is_some_and(|l| *l >= s) {
                            return false;
                        }
                        *last = Some(s);
                    }
                    expect_key = false;
                }
                _ => {}
            }
        }
        true
    }

    fn answer() -> TraverseAccepted {
        let net =
            crate::network::Network::new("n", crate::core::model::ModelConfig::default()).unwrap();
        TraverseAccepted {
            network: "n".into(),
            revision: 3,
            traverse: "R03-D".into(),
            arrival: Arrival {
                observations: 12,
                new_stations: vec!["A".into(), "B".into()],
                innovation: Innovation::new(1.5, 4),
            },
            quality: crate::analysis::views::quality(&net),
            linearization: Some(Linearization::default()),
        }
    }

    #[test]
    fn an_answer_has_sorted_keys_at_every_level_and_reads_back_the_same() {
        let a = answer();
        let text = serde_json::to_string(&a).unwrap();
        assert!(keys_sorted(&text), "{text}");
        // The derived order of `Quality` is not alphabetical, so this checks
        // that nested objects are sorted too.
        assert!(!keys_sorted(&serde_json::to_string(&a.quality).unwrap()));
        assert_eq!(serde_json::from_str::<TraverseAccepted>(&text).unwrap(), a);
    }

    #[test]
    fn an_answer_stored_before_linearization_existed_is_served_without_it() {
        let mut a = answer();
        a.linearization = None;
        let text = serde_json::to_string(&a).unwrap();
        assert!(!text.contains("linearization"), "{text}");
        let back: TraverseAccepted = serde_json::from_str(&text).unwrap();
        assert_eq!(back, a);
        assert_eq!(serde_json::to_string(&back).unwrap(), text);
    }
}
