"""The peers of `cargo bench --bench ingest`: SciPy SuperLU and GTSAM iSAM2.

The Rust bench writes one simulated survey's final linear least-squares
problem into a directory (see `benches/ingest/peers.rs` for the files) and
runs `python peers.py DIR`. This script times

- SciPy SuperLU (`scipy.sparse.linalg.splu`): one factorization and one solve
  of the normal matrix N = A'PA + P2 that isnet assembled (assembly and the
  conversion to CSC are not counted), median of a few repeats, with the
  orderings `ISNET_BENCH_SUPERLU_ORDERINGS` lists: SuperLU's setting for
  symmetric positive definite matrices (`MMD_AT_PLUS_A`: minimum degree on
  A'+A, symmetric mode, no pivoting) and SciPy's default (`COLAMD`, which
  fills in badly here: 31 million entries in L+U at u = 21,620, against 1.9
  million);
- GTSAM iSAM2: one `update` per traverse in the order of arrival (the
  constraints first), each with the traverse's factors: one JacobianFactor
  per observed point (its two whitened rows, on the keys of the point's
  station, the traverse's origin station and the traverse's system
  parameters), one for the five system-parameter priors and one per
  constraint (update 0, not timed), each wrapped in a
  LinearContainerFactor so that iSAM2 can re-linearize it. Keys are
  `gtsam.Vector` values: 2 components per station, 5 per traverse. New keys
  enter at 0, isnet's X0 (a station's first observation, system parameters
  at 0).

iSAM2 runs in the variants `ISNET_BENCH_ISAM2_VARIANTS` lists (the first is
the measure the bench's table shows):

- `default`: re-linearization on, as GTSAM ships it: `relinearizeThreshold`
  0.1 (in the internal units: 0.1" is about 3 m for a station, 0.1 ppm for a
  scale or misalignment, 0.1" for the Schuler amplitude), `relinearizeSkip`
  10 (the check runs at every 10th update);
- `every`: the same threshold, checked at every update (`relinearizeSkip` 1);
- `off`: re-linearization off.

When iSAM2 checks, a key whose estimate has moved more than the threshold
from its linearization point gets a new one, and every factor on it is
re-linearized there and re-eliminated with every clique above it (fluid
re-linearization). The factors are already linear, so a
LinearContainerFactor re-linearized at a new point keeps its Jacobian and
moves its right-hand side: the answer is the same, and the cost is iSAM2's
real re-linearization work except the evaluation of a nonlinear model
(which custom Python factors would make far slower than GTSAM's own). Keys
past the threshold are the new stations (their X0 is up to 2" off) and the
system parameters the new traverse moves.

`ISNET_BENCH_PEER_REPEATS` (default 5) sets SuperLU's repeats and
`ISNET_BENCH_ISAM2_THRESHOLD` (default 0.1) iSAM2's threshold. The script
prints one line `PEERS_JSON {...}` that the bench parses. Both peers'
solutions are compared with isnet's (max absolute difference in internal
units: arcseconds for stations, ppm or arcseconds for system parameters), so
that a peer that solved another problem shows up.
"""

import json
import os
import platform
import statistics
import sys
import time

import numpy as np
import scipy
import scipy.sparse as sp
import scipy.sparse.linalg as spla


class TooManyKeys(Exception):
    """A factor on more than three keys: gtsam's Python `JacobianFactor`
    takes at most three (key, block) pairs. The correlated model
    (`ISNET_BENCH_TAU_MINUTES`) whitens a traverse's rows together, so each
    row then reaches every station of its traverse; iSAM2 is not run then,
    SuperLU still is."""


def load(directory, name, dtype):
    return np.fromfile(os.path.join(directory, name), dtype=dtype)


def superlu(n_csc, rhs, x_isnet, repeats, orderings):
    """Median factor and solve times (ms) of splu with each ordering."""
    known = {
        "COLAMD": dict(permc_spec="COLAMD"),
        "MMD_AT_PLUS_A": dict(
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options=dict(SymmetricMode=True),
        ),
    }
    results = {}
    for name in orderings:
        if name not in known:
            raise SystemExit(f"unknown SuperLU ordering {name!r}; known: {', '.join(known)}")
        kwargs = known[name]
        factor, solve, total = [], [], []
        x = None
        for _ in range(repeats):
            t0 = time.perf_counter()
            lu = spla.splu(n_csc, **kwargs)
            t1 = time.perf_counter()
            x = lu.solve(rhs)
            t2 = time.perf_counter()
            factor.append((t1 - t0) * 1e3)
            solve.append((t2 - t1) * 1e3)
            total.append((t2 - t0) * 1e3)
        results[name] = {
            "ordering": name,
            "factor_ms": statistics.median(factor),
            "solve_ms": statistics.median(solve),
            "total_ms": statistics.median(total),
            "fill_nnz": int(lu.L.nnz + lu.U.nnz),
            "max_diff": float(np.max(np.abs(x - x_isnet))),
        }
    return results


def isam2(directory, meta, x_isnet, threshold, variants):
    """Builds each update's factors (not timed), then times iSAM2 with
    re-linearization on (the measure) and off (to show what it costs)."""
    import gtsam

    keys = meta["keys"]  # [first parameter index, dimension] per key
    key_of = np.empty(meta["u"], dtype=np.int64)
    comp_of = np.empty(meta["u"], dtype=np.int64)
    for k, (first, dim) in enumerate(keys):
        key_of[first : first + dim] = k
        comp_of[first : first + dim] = np.arange(dim)

    factor_update = load(directory, "factor_update.u32", np.uint32)
    row_factor = load(directory, "row_factor.u32", np.uint32)
    row_b = load(directory, "row_b.f64", np.float64)
    entry_row = load(directory, "entry_row.u32", np.uint32)
    entry_col = load(directory, "entry_col.u32", np.uint32)
    entry_val = load(directory, "entry_val.f64", np.float64)

    # Rows of each factor, in order (the bench writes them contiguously).
    rows_of = [[] for _ in range(len(factor_update))]
    for r, f in enumerate(row_factor):
        rows_of[f].append(r)
    entries_of = [[] for _ in range(len(row_b))]
    for e, r in enumerate(entry_row):
        entries_of[r].append(e)

    zeros = gtsam.Values()
    for k, (_, dim) in enumerate(keys):
        zeros.insert(k, np.zeros(dim))

    updates = meta["updates"]
    graphs = [gtsam.NonlinearFactorGraph() for _ in range(updates)]
    new_values = [gtsam.Values() for _ in range(updates)]
    seen = set()
    for f, rows in enumerate(rows_of):
        u = int(factor_update[f])
        fkeys = []
        for r in rows:
            for e in entries_of[r]:
                k = int(key_of[entry_col[e]])
                if k not in fkeys:
                    fkeys.append(k)
        if len(fkeys) > 3:
            raise TooManyKeys(
                f"factor {f} has {len(fkeys)} keys, gtsam's Python JacobianFactor takes at most 3"
            )
        blocks = {k: np.zeros((len(rows), keys[k][1])) for k in fkeys}
        b = np.empty(len(rows))
        for i, r in enumerate(rows):
            b[i] = row_b[r]
            for e in entries_of[r]:
                c = entry_col[e]
                blocks[int(key_of[c])][i, comp_of[c]] += entry_val[e]
        args = []
        for k in fkeys:
            args += [k, blocks[k]]
        unit = gtsam.noiseModel.Unit.Create(len(rows))
        jacobian = gtsam.JacobianFactor(*args, b, unit)
        graphs[u].add(gtsam.LinearContainerFactor(jacobian, zeros))
        for k in fkeys:
            if k not in seen:
                seen.add(k)
                # New parameters enter at their X0, as in isnet.
                new_values[u].insert(k, np.zeros(keys[k][1]))

    return [run_isam2(graphs, new_values, keys, x_isnet, threshold, v) for v in variants]


VARIANTS = {"default": (True, 10), "every": (True, 1), "off": (False, 10)}


def run_isam2(graphs, new_values, keys, x_isnet, threshold, variant):
    """One iSAM2 run over the prepared updates; times and counts."""
    import gtsam

    relinearize, skip = VARIANTS[variant]
    params = gtsam.ISAM2Params()
    params.enableRelinearization = relinearize
    params.setRelinearizeThreshold(threshold)
    params.relinearizeSkip = skip
    solver = gtsam.ISAM2(params)
    updates = len(graphs)
    times, marked, reeliminated, relinearized = [], [], [], []
    theta = None
    for u in range(updates):
        t0 = time.perf_counter()
        result = solver.update(graphs[u], new_values[u])
        t1 = time.perf_counter()
        if u == 0:  # update 0 holds the constraints, before any traverse
            continue
        times.append((t1 - t0) * 1e3)
        marked.append(result.getVariablesRelinearized())
        reeliminated.append(result.getVariablesReeliminated())
        if u >= updates - 11:
            # getVariablesRelinearized counts the fluid set (the re-linearized
            # keys and every key above them in the tree); the keys whose
            # linearization point moved are counted here, outside the timing.
            point = solver.getLinearizationPoint()
            now = {k: point.atVector(k) for k in range(len(keys)) if point.exists(k)}
            if theta is not None:
                relinearized.append(
                    sum(1 for k, v in theta.items() if not np.array_equal(v, now[k]))
                )
            theta = now
    t0 = time.perf_counter()
    solver.calculateEstimate()
    estimate_ms = (time.perf_counter() - t0) * 1e3
    best = solver.calculateBestEstimate()
    max_diff = 0.0
    for k, (first, dim) in enumerate(keys):
        v = best.atVector(k)
        max_diff = max(max_diff, float(np.max(np.abs(v - x_isnet[first : first + dim]))))
    return {
        "variant": variant,
        "update_ms": times,
        "last10_ms": statistics.median(times[-10:]),
        "p50_ms": statistics.median(times),
        "last10_relinearized": statistics.median(relinearized) if relinearized else 0,
        "last10_marked": statistics.median(marked[-10:]),
        "last10_reeliminated": statistics.median(reeliminated[-10:]),
        "keys": len(keys),
        "estimate_ms": estimate_ms,
        "threshold": threshold,
        "skip": skip,
        "relinearization": relinearize,
        "max_diff": max_diff,
    }


def main():
    directory = sys.argv[1]
    repeats = int(os.environ.get("ISNET_BENCH_PEER_REPEATS", "5"))
    threshold = float(os.environ.get("ISNET_BENCH_ISAM2_THRESHOLD", "0.1"))
    orderings = os.environ.get("ISNET_BENCH_SUPERLU_ORDERINGS", "MMD_AT_PLUS_A,COLAMD").split(",")
    variants = os.environ.get("ISNET_BENCH_ISAM2_VARIANTS", "default,every,off").split(",")
    for v in variants:
        if v not in VARIANTS:
            raise SystemExit(f"unknown iSAM2 variant {v!r}; known: {', '.join(VARIANTS)}")
    with open(os.path.join(directory, "meta.json")) as f:
        meta = json.load(f)
    u = meta["u"]
    x_isnet = load(directory, "x_isnet.f64", np.float64)
    rhs = load(directory, "rhs.f64", np.float64)
    n = sp.coo_matrix(
        (
            load(directory, "normal_val.f64", np.float64),
            (
                load(directory, "normal_row.u32", np.uint32),
                load(directory, "normal_col.u32", np.uint32),
            ),
        ),
        shape=(u, u),
    ).tocsc()  # sums the duplicates; not counted
    n.sort_indices()
    out = {
        "python": platform.python_version(),
        "scipy": scipy.__version__,
        "numpy": np.__version__,
        "u": u,
        "normal_nnz": int(n.nnz),
        "superlu": superlu(n, rhs, x_isnet, repeats, orderings),
    }
    try:
        import gtsam  # noqa: F401
        from importlib.metadata import version

        out["gtsam"] = version("gtsam")
        out["isam2"] = isam2(directory, meta, x_isnet, threshold, variants)
    except (ImportError, TooManyKeys) as e:
        out["isam2_error"] = str(e)
    print("PEERS_JSON " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
