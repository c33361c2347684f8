//! Served networks and their persistence; nothing of HTTP.
//!
//! It imports the layers below it ([`crate::core`], [`crate::network`],
//! [`crate::analysis`], [`crate::offline`]).
//!
//! - [`journal`]: what changes a served network (the journal's entries)
//!   and [`journal::TraverseAccepted`], the one typed answer to a posted
//!   traverse on the wire, in the journal, in snapshots and in the log.
//! - [`served`]: a served network (network, posted answers, history) and
//!   how journal entries apply to it.
//! - [`store`]: the embedded SQLite store: networks and their journals.
//! - [`snapshot`]: durable snapshots of each served network, written in
//!   the background, from which a restart replays only the journal after
//!   them.

pub mod journal;
pub mod served;
pub mod snapshot;
pub mod store;
