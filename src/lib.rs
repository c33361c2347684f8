//! # isnet
//!
//! Rigorous, self-calibrating network adjustment of inertial surveys, after
//! Hannah & Mueller (1981). Inertial traverses criss-cross an area; stations
//! shared by several traverses (crossovers) and a few control points let one
//! least-squares adjustment estimate every station's coordinates *and* each
//! traverse's systematic errors (two scale factors, two misalignments and a
//! Schuler-period sine amplitude), with full covariance.
//!
//! Traverses arrive one at a time and update the solution with Uotila's
//! sequential observation equations; a batch Gauss-Newton adjustment of every
//! stored observation is both the independent check and the re-solve.
//!
//! # Layout
//! The folders are the layers, lowest first; a module imports only its
//! own layer and the layers before it, and no module imports itself
//! through others (`tests/suite/architecture.rs` reads the imports from
//! the source and holds both; `docs/architecture.md` draws them).
//!
//! - [`core`]: the numerical core. The stochastic model, the survey's
//!   traverses and control points, the unknowns, the observation equations
//!   and the correlated model; the solution in its
//!   dense and blocked forms, their sequential (Uotila) updates, the one
//!   Gauss-Newton batch over both, the relinearization; the statistics and
//!   the binary codec the engine types encode themselves with. No async
//!   runtime, HTTP, SQLite or JSON values.
//! - [`network`]: one network's control, traverses and solution, with
//!   re-solves and rebuilds; the interface the service and the CLI use.
//! - [`analysis`]: what a solution says, read without changing it: the
//!   views of the wire contract, the bounds that let each write's quality
//!   summary test only what could hold its maxima, the check point fit,
//!   survey planning, the GeoJSON and CSV exports.
//! - [`offline`]: the data set format, CSV input, the simulator, the
//!   report and the correlation study.
//! - [`service`]: served networks and their persistence: the journal's
//!   entries and the typed answers, how entries apply, the SQLite store,
//!   the snapshots.
//! - [`http`]: the REST service of API.md: router, state, errors,
//!   extractors, one file per resource, and the server's start-up and
//!   shutdown.
//! - [`cmd`]: the `isnet` command line, one file per subcommand, and the
//!   field client of `isnet post`.
//! - [`telemetry`] (logging and request tracing), [`heap`] (glibc heap
//!   tuning, so that freed cofactor matrices go back to the system) and
//!   [`cpu`] (the check that this CPU runs what the build targets) support
//!   every layer and import none.
//!
//! The path of a posted traverse through them: `http::traverses` (extract),
//! `http` (queue, writer lock, a copy of the published state),
//! `service::served` (apply), `network` and `core` (validate, update,
//! relinearize), `analysis::bounds` and `analysis::views` (the quality
//! summary),
//! `service::store` (commit to the journal), `http` (publish, answer),
//! `service::snapshot` (in the background).

pub mod analysis;
pub mod cmd;
pub mod core;
pub mod cpu;
pub mod heap;
pub mod http;
pub mod network;
pub mod offline;
pub mod service;
pub mod telemetry;
