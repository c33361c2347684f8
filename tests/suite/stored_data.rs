//! Stored data stays readable: the data directory in
//! `tests/fixtures/store-v1/data`, written by main at cd759d2 (the version
//! before the layering of issue 14; `make.py` beside it says how), opens and
//! serves exactly the answers that version gave, byte for byte, both from its
//! snapshots and by full replay of its journals.
//!
//! No field is excluded from the comparison: the only times in these answers
//! are `updated_at`, which is the journal time of the last change (stored in
//! the fixture), and nothing in them measures the run. `/metrics` (request
//! counters and latencies of this run) is not among the requests for that
//! reason.
//!
//! The re-posts answer bytes stored in the journal and must never change. The
//! GETs answer what the engine computes from the stored data: a change meant
//! to compute differently re-records them from the same data directory with
//! `make.py --answers-only` (which checks the re-posts again), and says so.

use crate::common;

use serde::Deserialize;
use std::path::{Path, PathBuf};

/// One recorded request and the answer the old version gave.
#[derive(Debug, Deserialize)]
struct Recorded {
    method: String,
    path: String,
    /// The body of a POST (a re-post of an accepted traverse).
    #[serde(default)]
    request: Option<serde_json::Value>,
    status: u16,
    content_type: Option<String>,
    etag: Option<String>,
    /// File under `answers/` holding the body.
    body: String,
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/store-v1")
}

/// A copy of the fixture's data directory (serving it writes: a restart owes
/// a snapshot of what it replayed), without the snapshots when `snapshots`
/// is false.
fn copy_data(snapshots: bool) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for entry in std::fs::read_dir(fixture().join("data")).unwrap() {
        let entry = entry.unwrap();
        let name = entry.file_name();
        if !snapshots && name == isnet::service::snapshot::SNAPSHOT_FILE {
            continue;
        }
        std::fs::copy(entry.path(), dir.path().join(&name)).unwrap();
    }
    assert_eq!(
        dir.path()
            .join(isnet::service::snapshot::SNAPSHOT_FILE)
            .exists(),
        snapshots
    );
    dir
}

/// Serves a copy of the fixture and asserts every recorded answer.
fn serves_the_recorded_answers(snapshots: bool) {
    let recorded: Vec<Recorded> =
        serde_json::from_slice(&std::fs::read(fixture().join("requests.json")).unwrap()).unwrap();
    assert!(recorded.len() > 50, "the fixture lists its requests");
    let data = copy_data(snapshots);
    let (_server, url) = common::start_binary(data.path());
    let agent = common::agent();
    for r in &recorded {
        let target = format!("{url}{}", r.path);
        let mut answer = match (r.method.as_str(), &r.request) {
            ("GET", None) => agent.get(&target).call().unwrap(),
            ("POST", Some(body)) => agent.post(&target).send_json(body).unwrap(),
            other => panic!("unexpected recorded request {other:?}"),
        };
        let header = |name: &str| {
            answer
                .headers()
                .get(name)
                .map(|v| v.to_str().unwrap().to_string())
        };
        let (content_type, etag) = (header("content-type"), header("etag"));
        let what = format!("{} {} (snapshots: {snapshots})", r.method, r.path);
        assert_eq!(answer.status().as_u16(), r.status, "{what}");
        assert_eq!(content_type, r.content_type, "{what}: content type");
        assert_eq!(etag, r.etag, "{what}: ETag");
        let body = answer.body_mut().read_to_vec().unwrap();
        let expected = std::fs::read(fixture().join("answers").join(&r.body)).unwrap();
        assert!(
            body == expected,
            "{what}: the body differs from answers/{}\n got: {}\nwant: {}",
            r.body,
            String::from_utf8_lossy(&body),
            String::from_utf8_lossy(&expected)
        );
    }
}

#[test]
fn a_store_of_the_previous_version_serves_the_same_bytes_from_its_snapshots() {
    serves_the_recorded_answers(true);
}

#[test]
fn a_store_of_the_previous_version_serves_the_same_bytes_by_full_replay() {
    serves_the_recorded_answers(false);
}
