//! The numerical core: the mathematics of DESIGN.md and nothing else.
//!
//! No async runtime, no HTTP, no SQLite and no JSON values (the module
//! graph test, `tests/suite/architecture.rs`, holds it to that). It imports
//! only itself; every other layer imports it. Failures are
//! [`error::AdjustmentError`]; client input never panics here.
//!
//! From the bottom:
//! - [`error`]: the typed failures.
//! - [`geodesy`]: GRS80 radii, metres per arcsecond, error ellipses.
//! - [`params`]: the unknowns, their names and internal units.
//! - [`model`]: the stochastic model (configuration, validation, the
//!   weights of DESIGN.md section 3).
//! - [`survey`]: what is observed: traverses and control points, their
//!   wire shapes and validation.
//! - [`observation`]: the paper's observation equations, linearized into
//!   rows.
//! - [`correlation`]: the correlated model of DESIGN.md section 8: each
//!   traverse's covariance in time, whitened rows, correlated w-tests.
//! - [`stats`]: chi-square tests, redundancy and minimal detectable bias.
//! - [`codec`]: the binary framing of snapshots (exact `f64` bits, bulk
//!   slices); the engine types encode themselves in `codec` child modules.
//! - [`factors`]: what an adjustment observes ([`factors::Observed`]), its
//!   rows at an estimate, v'Pv over them and the one check of a row's
//!   weight.
//! - [`dense`]: the dense form of a solution (the whole cofactor matrix)
//!   and the sequential (Uotila) update on it.
//! - [`blocked`]: Helmert blocking for large networks: the blocked form (a
//!   dense solution over the junctions, inner groups' conditionals), its
//!   sequential update and its batch normal equations.
//! - [`linearization`]: where each traverse's rows in a solution's
//!   cofactors were linearized, and why the tests of its rows need it.
//! - [`solution`]: [`solution::Solution`], the dense or the blocked form
//!   with its linearization points, and what the views read of it
//!   (estimate, cofactors, v'Pv, the cofactors a row's test uses).
//! - [`batch`]: the batch Gauss-Newton adjustment, one driver over both
//!   forms, each giving its solve of the normal equations.
//! - [`relinearization`]: after each update, Gauss-Newton steps with the
//!   solution's cofactors that keep the estimate on the batch solution.
//!
//! From [`factors`] on, each engine module imports only those before it.

pub mod batch;
pub mod blocked;
pub mod codec;
pub mod correlation;
pub mod dense;
pub mod error;
pub mod factors;
pub mod geodesy;
pub mod linearization;
pub mod model;
pub mod observation;
pub mod params;
pub mod relinearization;
pub mod solution;
pub mod stats;
pub mod survey;
