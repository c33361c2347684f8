//! What a network's solution says, read without changing it.
//!
//! It imports [`crate::core`] and [`crate::network`], never the service,
//! the HTTP layer or the offline tools.
//!
//! - [`views`]: stations, traverses, residuals, quality and check points as
//!   the wire contract shows them.
//! - [`bounds`]: what earlier revisions' quality summaries bound, so that
//!   the next tests only what could hold its largest |w| and station sigma.
//! - [`diagnostics`]: the Helmert fit of check points and the
//!   single-traverse smoothing baseline.
//! - [`planning`]: predicted precision and reliability of planned
//!   traverses.
//! - [`export`]: the solution as GeoJSON (for GIS) and as a station CSV.

pub mod bounds;
pub mod diagnostics;
pub mod export;
pub mod planning;
pub mod views;
