//! The integration tests, one binary (each test binary links the whole crate,
//! so one is built and linked once instead of fourteen times). Each module is
//! one former test file; `common` is the one harness (shared with the
//! benchmark, hence its place outside this directory).
//!
//! Run one module with a filter: `cargo test --release --test suite crash`.
//!
//! - The numerical core against independent references: `small_network`
//!   (the paper's equations written out again), `sequential_vs_batch` and
//!   `engines` and `correlated_blocked` (property tests; their regression seeds are the
//!   `.proptest-regressions` files beside them), `network_changes`,
//!   `degenerate`, `blunders`, `truth_recovery`, `manitoba`, `diagnostics`;
//!   `gauss_newton` is a measurement run by hand (ignored).
//! - The service in process, over real HTTP (`common::TestApp`):
//!   `bad_input`, `concurrency`, `csv_in`, `exchange` (GDAL), `ingest`,
//!   `monitoring` (Prometheus), `planning`, `reliability`, `robustness`,
//!   `security`, `semantics`, `snapshots`, `dashboard` (Chromium); or the
//!   router called directly: `hostile`, `openapi`.
//! - The real binary as a child process (`common::Server`): `cli`, `crash`,
//!   `readonly`, `stored_data`.

#[path = "../common/mod.rs"]
mod common;

mod architecture;
mod bad_input;
mod blunders;
mod cli;
mod concurrency;
mod correlated_blocked;
mod crash;
mod csv_in;
mod dashboard;
mod degenerate;
mod diagnostics;
mod engines;
mod exchange;
mod gauss_newton;
mod hostile;
mod ingest;
mod manitoba;
mod monitoring;
mod network_changes;
mod openapi;
mod planning;
mod readonly;
mod reliability;
mod robustness;
mod security;
mod semantics;
mod sequential_vs_batch;
mod small_network;
mod snapshots;
mod stored_data;
mod truth_recovery;
