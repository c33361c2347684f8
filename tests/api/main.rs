//! Integration tests over real HTTP: the app on port 0 with a temporary data
//! directory.

mod bad_input;
mod concurrency;
mod csv_in;
mod dashboard;
mod exchange;
mod helpers;
mod ingest;
mod monitoring;
mod openapi;
mod planning;
mod reliability;
mod robustness;
mod security;
mod semantics;
mod snapshots;
