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
//! - [`error`]: the typed failures of the numerical core.
//! - [`model`]: model configuration, traverses and control points, their wire
//!   shapes and validation; the weights of DESIGN.md section 3.
//! - [`params`]: the unknowns, their names and internal units.
//! - [`geodesy`]: GRS80 radii, metres per arcsecond, error ellipses.
//! - [`observation`]: the paper's observation equations, linearized into rows.
//! - [`correlation`]: the correlated model of DESIGN.md section 8: each
//!   traverse's covariance in time, whitened rows, correlated w-tests.
//! - [`factors`]: what an adjustment observes ([`factors::Observed`]), its
//!   observation rows at an estimate, v'Pv over them and the one check of a
//!   row's weight.
//! - [`dense`]: the dense form of a solution (the whole cofactor matrix)
//!   and the sequential (Uotila) update on it.
//! - [`blocked`]: Helmert blocking for large networks: the blocked form
//!   (a dense solution over the junctions, inner groups' conditionals), its
//!   sequential update and its batch normal equations.
//! - [`solution`]: [`solution::Solution`], the dense or the blocked form,
//!   and what the views read of it (estimate, cofactors, v'Pv).
//! - [`batch`]: the batch Gauss-Newton adjustment, one driver over both
//!   forms, each giving its solve of the normal equations.
//! - [`relinearization`]: after each update, Gauss-Newton steps with the
//!   solution's cofactors that keep the estimate on the batch solution.
//!
//!   From [`factors`] to [`relinearization`] each engine module imports
//!   only those listed before it.
//! - [`network`]: one network's control, traverses and solution, with
//!   re-solves and rebuilds; the interface the service and the CLI use.
//! - [`views`]: stations, traverses, residuals, quality and check points as
//!   the wire contract shows them.
//! - [`planning`]: predicted precision and reliability of planned traverses.
//! - [`stats`]: chi-square tests, redundancy and minimal detectable bias.
//! - [`dataset`]: the offline data set format and `isnet adjust`.
//! - [`csv_in`]: traverses and whole surveys from CSV.
//! - [`export`]: the solution as GeoJSON (for GIS) and as a station CSV.
//! - [`simulate`]: area surveys with known truth.
//! - [`diagnostics`]: the Helmert fit of check points and the single-traverse
//!   smoothing baseline.
//! - [`report`]: `isnet report`, the paper's analysis as Markdown and SVG.
//! - [`study`]: the diagonal and the correlated model on correlated
//!   simulated surveys (sigma0^2, global test, NEES).
//! - [`journal`]: what changes a served network (the journal's entries) and
//!   [`journal::TraverseAccepted`], the one typed answer to a posted
//!   traverse on the wire, in the journal, in snapshots and in the log.
//! - [`store`]: the embedded SQLite store: networks and their journals.
//! - [`codec`]: the binary framing of snapshots (exact `f64` bits, bulk
//!   slices); the engine types encode themselves in `codec` child modules.
//! - [`snapshot`]: durable snapshots of each served network, written in the
//!   background, from which a restart replays only the journal after them.
//! - [`service`]: a served network (network, posted answers, history) and
//!   how journal entries apply to it.
//! - [`http`]: the REST service of API.md: router, handlers, errors, state.
//! - [`telemetry`]: logging and request tracing.
//! - [`heap`]: glibc heap tuning, so that freed cofactor matrices go back
//!   to the system.
//! - [`serve`]: `isnet serve`: start-up, listening, graceful shutdown.
//! - [`client`]: `isnet post`, the field client.
//! - [`cmd`]: the `isnet` command line, one file per subcommand.
//!
//! The numerical core ([`model`] to [`simulate`]) has no async runtime and
//! no HTTP in it; it fails with [`error::AdjustmentError`] and does not panic on
//! client input.

pub mod batch;
pub mod blocked;
pub mod client;
pub mod cmd;
pub mod codec;
pub mod correlation;
pub mod csv_in;
pub mod dataset;
pub mod dense;
pub mod diagnostics;
pub mod error;
pub mod export;
pub mod factors;
pub mod geodesy;
pub mod heap;
pub mod http;
pub mod journal;
pub mod model;
pub mod network;
pub mod observation;
pub mod params;
pub mod planning;
pub mod relinearization;
pub mod report;
pub mod serve;
pub mod service;
pub mod simulate;
pub mod snapshot;
pub mod solution;
pub mod stats;
pub mod store;
pub mod study;
pub mod telemetry;
pub mod views;
