"""COMPleib benchmark: structured H-infinity synthesis on the plants of models/compleib.

For each plant and controller order (0: static output feedback; 1, 2; ``full``: the plant's
order), one ``hinf`` objective on the channel ``P`` (all of w to all of z), ``--starts``
seeded random starts through :func:`mackopt.synthesis.multistart.run_batch`. Per plant
and order it prints the best verified gamma (exact: SLICOT ab13dd on the closed loop, with
closed-loop stability by eigenvalues), the wall time, the starts that verified, and the
reference with the ratio to it:

* full order: the certified full-order optimum in models/compleib/PROVENANCE.json
  (python-control ``hinfsyn``, epsilon-regularized where the plant is singular, the
  controller's exact norm certified on the original plant);
* order 0: HIFOO 3.501's value where published (AC15 15.2919, HE4 22.8382, DLR2 4006.6,
  HF2D11 77237; docs/references.md);
* every order: the full-order optimum is a lower bound.

Optionally the fixed-order peer PyGRANSO runs the same plants, orders and number of
starts (``--peer-python`` of its own virtual environment and ``--peer-script`` /
``--peer-verify``, the driver and the exact check that ship with it); its controller is
checked exactly with the same SLICOT norm, and the table adds the peer's exact gamma and
time and the ratios.

Run (from the repository root)::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/compleib.py
    PYTHONPATH=. python benchmarks/compleib.py --plants AC4,AC15 --orders 0,full --starts 2

The table goes to stdout, progress lines to stderr, all figures as JSON to ``--out``
(rewritten atomically after every plant and order; a rerun resumes from it).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process; set before NumPy loads

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from mackopt.errors import MackoptError  # noqa: E402
from mackopt.jsonio import write_json_atomic  # noqa: E402
from mackopt.synthesis.multistart import run_batch  # noqa: E402
from mackopt.synthesis.plant import LFTPlant  # noqa: E402
from mackopt.synthesis.requirements import Requirement, SolverOptions, SynthesisProblem  # noqa: E402
from mackopt.synthesis.structures import ControllerStructure  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
COMPLEIB = ROOT / "models" / "compleib"
DEFAULT_PLANTS = (
    "AC1,AC2,AC3,AC4,AC5,AC6,AC7,AC8,AC9,AC11,AC12,AC15,AC16,AC17,HE1,HE2,HE3,HE4,HE5,"
    "REA1,REA2,REA3,DIS1,DIS2,DIS3,DIS4,TG1,DLR2,HF2D11"
)


def _problem(
    name: str, order: str, max_wall_s: float | None = None, start_gain_decades: float = 0.0
) -> SynthesisProblem:
    plant = LFTPlant.from_npz(COMPLEIB / f"{name}.npz")
    n = plant.nx if order == "full" else int(order)
    kind = "static" if n == 0 else "full"
    s = ControllerStructure(kind, n, ny=plant.ny, nu=plant.nu, strictly_proper=False)
    opts = SolverOptions(max_wall_s=max_wall_s, start_gain_decades=start_gain_decades)
    return SynthesisProblem(
        plant, s, [Requirement("hinf", "P")], name=f"{name}_{order}", options=opts
    )


def _references(prov: dict, name: str, order: str) -> dict:
    plant = prov["plants"][name]
    full = (plant.get("hinfsyn") or {}).get("certified")
    out = {"full_order": full}
    hifoo = prov["order0_references"]["values"].get(name)
    if order == "0" and hifoo:
        out["hifoo"] = hifoo["hifoo"]
        out["hinfstruct"] = hifoo["hinfstruct"]
    return out


def _peer(args, name: str, order: str, starts: int) -> dict:
    """The peer's run (its exact gamma by its verification script) or why there is none."""
    n = LFTPlant.from_npz(COMPLEIB / f"{name}.npz").nx if order == "full" else int(order)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "peer.json"
        t0 = time.perf_counter()
        cmd = [args.peer_python, args.peer_script, str(COMPLEIB / f"{name}.npz"), str(n)]
        try:
            run = subprocess.run(
                cmd + [str(starts), str(out)],
                capture_output=True,
                text=True,
                timeout=args.peer_cap_s,
            )
        except subprocess.TimeoutExpired:
            return {"error": f"over --peer-cap-s {args.peer_cap_s:g} s", "time_s": args.peer_cap_s}
        wall = time.perf_counter() - t0
        if run.returncode != 0 or not out.exists():
            return {"error": (run.stderr or run.stdout)[-300:], "time_s": wall}
        ver = subprocess.run(
            [sys.executable, args.peer_verify, str(out)], capture_output=True, text=True
        )
        try:
            doc = json.loads(ver.stdout.strip().splitlines()[-1])
        except (ValueError, IndexError):
            return {"error": ver.stderr[-300:], "time_s": wall}
        absc = doc.get("abscissa")
        return {
            "exact_hinf": doc.get("exact_hinf"),
            "stable": None if absc is None else bool(absc < 0),
            "abscissa": absc,
            "grid": doc.get("grid"),
            "feasible_starts": doc.get("feasible_starts"),
            "time_s": wall,
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", default=DEFAULT_PLANTS)
    ap.add_argument("--orders", default="0,1,2,full")
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/compleib.json"))
    ap.add_argument("--peer-python", default=None, help="python of the peer's own venv")
    ap.add_argument("--peer-script", default=None, help="the peer's granso_fixed_order.py")
    ap.add_argument("--peer-verify", default=None, help="the peer's verify_peer.py")
    ap.add_argument("--peer-cap-s", type=float, default=1800.0)
    ap.add_argument(
        "--max-wall-s",
        type=float,
        default=None,
        help="wall-time limit of one mackopt start (s; its best verified iterate is kept)",
    )
    ap.add_argument(
        "--start-gain-decades",
        type=float,
        default=0.0,
        help="spread of the random starts' gain scale (SolverOptions.start_gain_decades)",
    )
    args = ap.parse_args(argv)
    if args.peer_python and not (args.peer_script and args.peer_verify):
        ap.error("--peer-python needs --peer-script and --peer-verify")
    prov = json.loads((COMPLEIB / "PROVENANCE.json").read_text())
    plants = [p.strip() for p in args.plants.split(",") if p.strip()]
    orders = [o.strip() for o in args.orders.split(",") if o.strip()]
    unknown = [p for p in plants if p not in prov["plants"]]
    if unknown:
        ap.error(f"unknown plants {unknown}; known: {', '.join(prov['plants'])}")
    doc = json.loads(args.out.read_text()) if args.out.exists() else {}
    doc.setdefault("rows", {})
    doc["machine"] = {
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
    }
    doc["settings"] = {
        "starts": args.starts,
        "jobs": args.jobs,
        "seed": args.seed,
        "max_wall_s": args.max_wall_s,
        "start_gain_decades": args.start_gain_decades,
        "peer_cap_s": args.peer_cap_s if args.peer_python else None,
    }
    load = os.getloadavg()[0]
    doc["machine"]["load_average_at_start"] = load
    if load > 0.5:
        print(f"warning: load average {load:.2f}: timings inflated", file=sys.stderr)
    t_all = time.perf_counter()
    for name in plants:
        for order in orders:
            key = f"{name}/{order}"
            if key in doc["rows"]:
                continue
            print(f"[{time.perf_counter() - t_all:7.0f} s] {key} ...", file=sys.stderr)
            row: dict = {"plant": name, "order": order, **_references(prov, name, order)}
            t0 = time.perf_counter()
            try:
                prob = _problem(name, order, args.max_wall_s, args.start_gain_decades)
                batch = run_batch(prob, args.starts, seed=args.seed, jobs=args.jobs, progress=False)
                best = batch.best_verified
                row.update(
                    gamma=None if best is None else float(best["objective"]),
                    verified=batch.n_verified,
                    ran_away=batch.summary.get("ran_away", 0),
                    errors=batch.summary["errors"],
                )
            except MackoptError as exc:
                row.update(gamma=None, verified=0, error=str(exc))
            row["time_s"] = time.perf_counter() - t0
            if args.peer_python:
                row["peer"] = _peer(args, name, order, args.starts)
            doc["rows"][key] = row
            write_json_atomic(args.out, doc)
    _print_table(doc, plants, orders, args.starts)
    return 0


def _ratio(a, b) -> str:
    return f"{a / b:.4f}" if a is not None and b else "-"


def _print_table(doc: dict, plants: list[str], orders: list[str], starts: int) -> None:
    print(
        "| plant | order | gamma | verified | time (s) | reference | ratio | full order "
        "| peer gamma | peer time (s) |"
    )
    print("|---" * 10 + "|")
    t_m = t_p = 0.0
    worst_peer = []
    for name in plants:
        for order in orders:
            r = doc["rows"].get(f"{name}/{order}")
            if r is None:
                continue
            ref = r.get("hifoo") if order == "0" and r.get("hifoo") else r.get("full_order")
            ref_kind = "HIFOO" if order == "0" and r.get("hifoo") else "hinfsyn"
            if order not in ("0", "full") and ref_kind == "hinfsyn":
                ref_kind = "bound"
            g = r.get("gamma")
            peer = r.get("peer") or {}
            pg = peer.get("exact_hinf")
            t_m += r.get("time_s", 0.0)
            t_p += peer.get("time_s", 0.0)
            if g is not None and pg is not None and np.isfinite(pg):
                worst_peer.append(g / pg)
            gs = "-" if g is None else f"{g:.6g}"
            err = f" ({r['error'][:40]})" if r.get("error") else ""
            print(
                f"| {name} | {order} | {gs}{err} | {r.get('verified', 0)}/{starts} | "
                f"{r.get('time_s', 0.0):.1f} | {ref if ref is not None else '-'} ({ref_kind}) | "
                f"{_ratio(g, ref)} | {r.get('full_order') or '-'} | "
                f"{'-' if pg is None else f'{pg:.6g}'} | "
                f"{peer.get('time_s', float('nan')):.1f} |"
            )
    print(f"\ntotal time: mackopt {t_m:.0f} s" + (f", peer {t_p:.0f} s" if t_p else ""))
    if worst_peer:
        print(f"worst gamma ratio mackopt / peer: {max(worst_peer):.4f}")


if __name__ == "__main__":
    sys.exit(main())
