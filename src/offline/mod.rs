//! The offline tools: what `isnet adjust`, `simulate` and `report` run.
//!
//! It imports [`crate::core`], [`crate::network`] and [`crate::analysis`];
//! the service and the HTTP layer import it (CSV bodies, data sets), never
//! the other way.
//!
//! - [`dataset`]: the offline data set format and `isnet adjust`.
//! - [`csv_in`]: traverses and whole surveys from CSV.
//! - [`simulate`]: area surveys with known truth.
//! - [`report`]: `isnet report`, the paper's analysis as Markdown and SVG.
//! - [`study`]: the diagonal and the correlated model on correlated
//!   simulated surveys (sigma0^2, global test, NEES).

pub mod csv_in;
pub mod dataset;
pub mod report;
pub mod simulate;
pub mod study;
