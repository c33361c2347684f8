//! The peers of the ingest benchmark: SciPy SuperLU and GTSAM iSAM2, run by
//! `benches/peers.py` on the same survey in the same run.
//!
//! [`export`] writes the survey's least-squares problem, linearized at the
//! converged batch solution, into a directory of raw little-endian arrays
//! built with the crate's own row builder ([`isnet::core::factors::all_rows`]), as
//! [`isnet::core::batch::sparse_step`] assembles it:
//!
//! - `meta.json`: `u`, the number of updates (update 0 holds the constraints,
//!   update k the k-th traverse) and the keys (`[first parameter index,
//!   dimension]`: 2 per station, 5 per traverse's system parameters);
//! - `normal_row.u32`, `normal_col.u32`, `normal_val.f64`: every product of
//!   the normal matrix N = A'PA + P2 (both triangles, duplicates to be summed),
//!   and `rhs.f64`, A'P b;
//! - `row_factor.u32`, `row_b.f64` and `entry_row.u32`, `entry_col.u32`,
//!   `entry_val.f64`: the whitened rows (A / sigma, b / sigma) and the factor
//!   each belongs to; `factor_update.u32`, the update each factor arrives in.
//!   A factor is the rows of one traverse (or constraint) on one set of keys:
//!   one per observed point, one for the five priors of its system parameters;
//! - `x_isnet.f64`: isnet's solution, which both peers must reproduce.
//!
//! The problem is linear in the corrections x to X0 (internal units):
//! residuals `A (x - x_batch) + L` with A and L at the batch solution, i.e.
//! `A x - b` with `b = A x_batch - L`. Its solution is x_batch to within the
//! batch's convergence, so a peer's answer can be checked.

use isnet::core::factors::{Observed, all_rows};
use isnet::core::model::ModelConfig;
use isnet::core::solution::Solution;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;

/// The script that runs the peers.
const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/benches/peers.py");

/// Largest difference (internal units) between a peer's solution and
/// isnet's at which both solved the same problem: 1e-6" is 0.03 mm, far
/// above the batch's convergence (1e-9) and the rounding of a solve of this
/// conditioning, far below any difference a missing or wrong factor makes
/// (millimetres to metres).
pub const SAME_SOLUTION: f64 = 1e-6;

/// One SuperLU setting's times (`benches/peers.py`).
#[derive(Debug, Deserialize)]
pub struct SuperLu {
    /// Column ordering (`permc_spec`).
    pub ordering: String,
    /// Median factorization time, ms.
    pub factor_ms: f64,
    /// Median solve time, ms.
    pub solve_ms: f64,
    /// Median of factorization plus solve, ms.
    pub total_ms: f64,
    /// Entries of L and U.
    pub fill_nnz: usize,
    /// Largest |x - x_isnet|, internal units.
    pub max_diff: f64,
}

/// iSAM2's times (`benches/peers.py`).
#[derive(Debug, Deserialize)]
pub struct Isam2 {
    /// Which settings (`default`, `every`, `off`; see `benches/peers.py`).
    pub variant: String,
    /// Whether re-linearization was on.
    pub relinearization: bool,
    /// Time of each traverse's `update`, ms, in order of arrival.
    pub update_ms: Vec<f64>,
    /// Median of the last 10 updates, ms.
    pub last10_ms: f64,
    /// Median of all traverse updates, ms.
    pub p50_ms: f64,
    /// Median number of keys whose linearization point moved, last 10
    /// updates.
    pub last10_relinearized: f64,
    /// Median size of the fluid set (re-linearized keys and all above them
    /// in the tree; GTSAM's `getVariablesRelinearized`), last 10 updates.
    pub last10_marked: f64,
    /// Median number of keys re-eliminated, last 10 updates.
    pub last10_reeliminated: f64,
    /// Keys in all (stations and traverses).
    pub keys: usize,
    /// `calculateEstimate` after the last update, ms (not in the update).
    pub estimate_ms: f64,
    /// `relinearizeThreshold` (internal units).
    pub threshold: f64,
    /// `relinearizeSkip`.
    pub skip: usize,
    /// Largest |x - x_isnet| of the full back-substitution, internal units.
    pub max_diff: f64,
}

/// What the peer script printed.
#[derive(Debug, Deserialize)]
pub struct PeerRun {
    /// Python version.
    pub python: String,
    /// SciPy version.
    pub scipy: String,
    /// GTSAM version, when it imports.
    pub gtsam: Option<String>,
    /// Entries of N after summing duplicates.
    pub normal_nnz: usize,
    /// SuperLU by ordering.
    pub superlu: BTreeMap<String, SuperLu>,
    /// iSAM2 in each variant run, the table's measure first; none when
    /// GTSAM does not import.
    #[serde(default)]
    pub isam2: Vec<Isam2>,
    /// Why iSAM2 did not run.
    pub isam2_error: Option<String>,
}

impl PeerRun {
    /// The faster SuperLU setting: the peer at its best.
    pub fn best_superlu(&self) -> Option<&SuperLu> {
        self.superlu
            .values()
            .min_by(|a, b| a.total_ms.total_cmp(&b.total_ms))
    }
}

/// Files of the exported problem, in the order [`export`] writes them.
#[derive(Default)]
struct Arrays {
    normal_row: Vec<u32>,
    normal_col: Vec<u32>,
    normal_val: Vec<f64>,
    rhs: Vec<f64>,
    row_factor: Vec<u32>,
    row_b: Vec<f64>,
    entry_row: Vec<u32>,
    entry_col: Vec<u32>,
    entry_val: Vec<f64>,
    factor_update: Vec<u32>,
}

fn write_u32(dir: &Path, name: &str, values: &[u32]) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join(name))?);
    for v in values {
        f.write_all(&v.to_le_bytes())?;
    }
    f.flush()
}

fn write_f64(dir: &Path, name: &str, values: &[f64]) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join(name))?);
    for v in values {
        f.write_all(&v.to_le_bytes())?;
    }
    f.flush()
}

fn index(i: usize) -> u32 {
    u32::try_from(i).expect("index fits in u32")
}

/// Writes the problem of `items` (in order of arrival) linearized at the
/// converged batch solution `at` into `dir` (see the module doc).
pub fn export(
    dir: &Path,
    model: &ModelConfig,
    items: &[Observed<'_>],
    at: &Solution,
) -> std::io::Result<()> {
    let params = at.params();
    let u = params.len();
    let x: Vec<f64> = (0..u).map(|i| at.value(i) - params.x0(i)).collect();
    // Keys in parameter order: a station's two coordinates, a traverse's five
    // system parameters.
    let mut keys: Vec<(usize, usize)> = params
        .stations()
        .iter()
        .map(|id| (params.station(id).expect("listed station"), 2))
        .chain(
            params
                .traverses()
                .iter()
                .map(|id| (params.traverse(id).expect("listed traverse"), 5)),
        )
        .collect();
    keys.sort_unstable();
    let mut key_of = vec![u32::MAX; u];
    for (k, &(first, dim)) in keys.iter().enumerate() {
        key_of[first..first + dim].fill(index(k));
    }
    assert!(
        key_of.iter().all(|&k| k != u32::MAX),
        "every parameter keyed"
    );

    let mut a = Arrays {
        rhs: vec![0.0; u],
        ..Arrays::default()
    };
    let mut update = 0;
    for item in items {
        if matches!(item, Observed::Traverse(_)) {
            update += 1;
        }
        let (rows, _, _) = all_rows(model, std::slice::from_ref(item), params, |i| at.value(i))
            .expect("simulated traverses whiten");
        // One factor per set of keys within the item.
        let mut factors: BTreeMap<Vec<u32>, u32> = BTreeMap::new();
        for row in &rows {
            assert!(
                row.sigma.is_finite() && row.sigma > 0.0,
                "simulated sigmas are positive"
            );
            let mut row_keys: Vec<u32> = row.coefficients.iter().map(|&(i, _)| key_of[i]).collect();
            row_keys.sort_unstable();
            row_keys.dedup();
            let next = index(a.factor_update.len());
            let factor = *factors.entry(row_keys).or_insert_with(|| {
                a.factor_update.push(update);
                next
            });
            let b = row.coefficients.iter().map(|&(i, c)| c * x[i]).sum::<f64>() - row.misclosure;
            let w = 1.0 / (row.sigma * row.sigma);
            let r = index(a.row_b.len());
            a.row_factor.push(factor);
            a.row_b.push(b / row.sigma);
            for &(i, ci) in &row.coefficients {
                a.entry_row.push(r);
                a.entry_col.push(index(i));
                a.entry_val.push(ci / row.sigma);
                a.rhs[i] += ci * w * b;
                for &(j, cj) in &row.coefficients {
                    a.normal_row.push(index(i));
                    a.normal_col.push(index(j));
                    a.normal_val.push(ci * cj * w);
                }
            }
        }
    }
    let meta = serde_json::json!({
        "u": u,
        "updates": update + 1,
        "keys": keys.iter().map(|&(first, dim)| [first, dim]).collect::<Vec<_>>(),
    });
    std::fs::write(dir.join("meta.json"), meta.to_string())?;
    write_u32(dir, "normal_row.u32", &a.normal_row)?;
    write_u32(dir, "normal_col.u32", &a.normal_col)?;
    write_f64(dir, "normal_val.f64", &a.normal_val)?;
    write_f64(dir, "rhs.f64", &a.rhs)?;
    write_u32(dir, "row_factor.u32", &a.row_factor)?;
    write_f64(dir, "row_b.f64", &a.row_b)?;
    write_u32(dir, "entry_row.u32", &a.entry_row)?;
    write_u32(dir, "entry_col.u32", &a.entry_col)?;
    write_f64(dir, "entry_val.f64", &a.entry_val)?;
    write_u32(dir, "factor_update.u32", &a.factor_update)?;
    write_f64(dir, "x_isnet.f64", &x)
}

/// The Python that runs the peers: `ISNET_BENCH_PYTHON`, or the venv
/// `target/bench-venv`, created with SciPy and GTSAM 4.3 when missing.
pub fn python() -> Result<PathBuf, String> {
    if let Ok(p) = std::env::var("ISNET_BENCH_PYTHON") {
        return Ok(p.into());
    }
    let target = std::env::var("CARGO_TARGET_DIR").map_or_else(
        |_| Path::new(env!("CARGO_MANIFEST_DIR")).join("target"),
        PathBuf::from,
    );
    let venv = target.join("bench-venv");
    let python = venv.join("bin/python");
    if python.exists() {
        return Ok(python);
    }
    println!("peers: creating {} with scipy and gtsam", venv.display());
    let run = |cmd: &mut Command| -> Result<(), String> {
        let out = cmd.output().map_err(|e| format!("{cmd:?}: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "{cmd:?} failed: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ))
        }
    };
    run(Command::new("python3").args(["-m", "venv"]).arg(&venv))?;
    let installed = run(Command::new(venv.join("bin/pip")).args([
        "install",
        "--quiet",
        "scipy",
        "gtsam==4.3.0",
    ]));
    if let Err(e) = installed {
        // A half-made venv would be taken as ready next time.
        let _ = std::fs::remove_dir_all(&venv);
        return Err(e);
    }
    Ok(python)
}

/// Largest u at which iSAM2 also runs with the re-linearization check at
/// every update: above it, an update takes seconds (2.4 s at u = 21,620).
const EVERY_UPDATE_UP_TO: usize = 25_000;

/// Largest u at which SuperLU also runs with SciPy's default ordering,
/// COLAMD: it takes 13 s a factorization at u = 21,620.
const COLAMD_UP_TO: usize = 25_000;

/// Runs the peers on the problem of `u` parameters in `dir`. The OpenBLAS
/// overrides this machine may set slow a current numpy down; they are left
/// out for the peers' command only. `ISNET_BENCH_ISAM2_VARIANTS`, when set,
/// picks iSAM2's variants; otherwise GTSAM's defaults, then (up to
/// [`EVERY_UPDATE_UP_TO`]) the check at every update, then none.
/// `ISNET_BENCH_SUPERLU_ORDERINGS` likewise picks SuperLU's orderings;
/// otherwise the symmetric one, then (up to [`COLAMD_UP_TO`]) COLAMD.
pub fn run(python: &Path, dir: &Path, u: usize) -> Result<PeerRun, String> {
    let variants = std::env::var("ISNET_BENCH_ISAM2_VARIANTS").unwrap_or_else(|_| {
        if u <= EVERY_UPDATE_UP_TO {
            "default,every,off".into()
        } else {
            "default,off".into()
        }
    });
    let orderings = std::env::var("ISNET_BENCH_SUPERLU_ORDERINGS").unwrap_or_else(|_| {
        if u <= COLAMD_UP_TO {
            "MMD_AT_PLUS_A,COLAMD".into()
        } else {
            "MMD_AT_PLUS_A".into()
        }
    });
    let out = Command::new(python)
        .arg(SCRIPT)
        .arg(dir)
        .env("ISNET_BENCH_ISAM2_VARIANTS", variants)
        .env("ISNET_BENCH_SUPERLU_ORDERINGS", orderings)
        .env_remove("OPENBLAS_CORETYPE")
        .env_remove("OPENBLAS_L2_SIZE")
        .output()
        .map_err(|e| format!("{}: {e}", python.display()))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .find_map(|l| l.strip_prefix("PEERS_JSON "))
        .ok_or_else(|| {
            format!(
                "peers.py printed no result ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr).trim()
            )
        })?;
    serde_json::from_str(line).map_err(|e| format!("peers.py result: {e}"))
}
