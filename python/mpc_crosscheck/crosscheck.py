"""Solves the recorded MPC problems with OSQP, independently of Clarabel (GNC-031).

Each gnc/tests/data/mpc_*.json holds one QP in Clarabel's form,
    min 1/2 z'Pz + q'z  s.t.  A z + s = b,  s in {0}^n_zero x R+^n_nonneg,
written by `cargo run -p aeronav-gnc --example mpc_record`. This script solves it with OSQP
(l <= A z <= u: l = u = b on the zero-cone rows, l = -inf on the others), writes the reference
solution and objective into the file's "reference" field, and prints how far Clarabel's recorded
answer is from it. The Rust test `gnc/tests/mpc_crosscheck.rs` does the comparison that counts.

    pip install -r python/mpc_crosscheck/requirements.txt
    python3 python/mpc_crosscheck/crosscheck.py          # writes the references
    python3 python/mpc_crosscheck/crosscheck.py --check  # only compares, writes nothing
"""

import argparse
import glob
import json
import os
import sys

import numpy as np
import osqp
from scipy import sparse

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
DATA = os.path.join(ROOT, "gnc", "tests", "data")


def load_qp(qp):
    n, m = qp["n"], qp["m"]
    p_upper = sparse.csc_matrix((qp["p_nzval"], qp["p_rowval"], qp["p_colptr"]), shape=(n, n))
    a = sparse.csc_matrix((qp["a_nzval"], qp["a_rowval"], qp["a_colptr"]), shape=(m, n))
    b = np.array(qp["b"])
    q = np.array(qp["q"])
    lower = np.full(m, -np.inf)
    lower[: qp["n_zero"]] = b[: qp["n_zero"]]
    assert qp["n_zero"] + qp["n_nonneg"] == m
    return p_upper, q, a, lower, b


def solve(qp):
    p_upper, q, a, lower, upper = load_qp(qp)
    solver = osqp.OSQP()
    solver.setup(
        P=p_upper, q=q, A=a, l=lower, u=upper,
        eps_abs=1e-10, eps_rel=1e-10, eps_prim_inf=1e-9, eps_dual_inf=1e-9,
        max_iter=400000, polishing=True, verbose=False,
    )
    res = solver.solve()
    status = res.info.status
    if status in ("solved",):
        x = np.array(res.x)
        p_full = p_upper + sparse.triu(p_upper, 1).T
        obj = 0.5 * x @ (p_full @ x) + q @ x
        return {"solver": f"osqp {osqp.__version__}", "status": "solved",
                "objective": float(obj), "x": [float(v) for v in x],
                "polished": int(res.info.status_polish)}
    if "infeasible" in status:
        return {"solver": f"osqp {osqp.__version__}", "status": "infeasible", "osqp_status": status}
    raise RuntimeError(f"OSQP could not decide the problem: {status}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--check", action="store_true", help="compare only, do not write")
    args = ap.parse_args()
    files = sorted(glob.glob(os.path.join(DATA, "mpc_*.json")))
    if not files:
        sys.exit(f"no recordings in {DATA}")
    for path in files:
        with open(path) as f:
            doc = json.load(f)
        ref = solve(doc["qp"])
        cl = doc["clarabel"]
        line = f"{doc['name']:>16}: osqp {ref['status']:<10} clarabel {cl['status']:<10}"
        if ref["status"] == "solved" and cl["status"] == "solved":
            dx = np.max(np.abs(np.array(cl["x"]) - np.array(ref["x"])))
            dobj = abs(cl["objective"] - ref["objective"])
            line += f" objective {ref['objective']:.9g} |dobj| {dobj:.2e} max|dz| {dx:.2e}"
        print(line)
        if not args.check:
            doc["reference"] = ref
            with open(path, "w") as f:
                json.dump(doc, f)


if __name__ == "__main__":
    main()
