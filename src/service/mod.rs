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

/// Runs `op` on a thread of rayon's global pool and waits for it: how the
/// service runs a write, a replay, a plan and the views built from every
/// station or traverse (`http::tagged_built`).
///
/// Their parallel parts (faer's kernels, the relinearization's items, the
/// quality summary's traverses) fork with rayon. Forked from a thread
/// outside the pool (one of tokio's blocking threads), each parallel call
/// hands its work to the pool and sleeps until it comes back, two thread
/// wake-ups per call and a few hundred per write; forked on a worker, the
/// calling thread runs its share and the other worker steals the rest. On
/// this machine's two cores, the last ten writes of the 5,810-parameter
/// survey took (last-10 median, in-process) 13.7 and 14.3 ms from outside
/// the pool and 11.0 and 12.9 ms in it.
pub fn on_rayon_pool<R: Send>(op: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| op())
}
