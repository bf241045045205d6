"""Paper-size structured mixed H2/H-infinity synthesis: timings of the NLP formulations.

The problem (the paper's feedback set-up at full size, on a synthetic ROM set):

* ROM set :func:`mackopt.synthesis.testcases.synthetic_noise_amplifier` with six performance
  sensors in feedback (total ROM order 130; each closed-loop channel ``w -> z_i`` has
  6 + 10 + 9 + 10 = 35 plant states plus the 5 controller states, 40 in all);
* an order-5 tridiagonal, strictly proper controller that must be stable;
* minimize ``max_i ||z_i||_2`` (six H2 objectives, ``combine="max"``) subject to
  ``||0.5 S||_inf < 1`` and ``||W_KS KS||_inf < 1`` (weights of
  :func:`mackopt.synthesis.testcases.paper_weights`).

Measured, in one run:

1. the build time of the NLP of each formulation (``eliminated``, the default; ``gramian``,
   the structured Gramian equalities; ``gramian-full``, the straightforward one);
2. the default formulation on one core: ``--starts`` starts solved one after the other in
   this process (median time per converged and verified start, fraction of starts that
   converged and verified, best objective);
3. a batch of ``--batch`` starts through :func:`mackopt.synthesis.multistart.run_batch` with
   ``--jobs`` worker processes (wall time);
4. ONE start of ``gramian-full`` and one of ``gramian`` from the default's start 0, each in a
   subprocess killed when its wall time (build + solve) reaches ``--full-cap-s`` or the
   memory of the subprocesses reaches ``--mem-cap-gb``;
5. the ratio of the straightforward start's time to the default's median.

Run (from the repository root)::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python benchmarks/synth_paper_size.py
    PYTHONPATH=. python benchmarks/synth_paper_size.py --quick      # smoke check, < 3 min

The table goes to stdout, progress lines to stderr, all figures as JSON to ``--out``, with
one record per start (IPOPT status, objective, final parameters ``theta``, ``notes`` and the
per-solve ``history`` of :class:`mackopt.synthesis.nlp.StartResult`).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process; set before NumPy loads

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

_ROOT = str(Path(__file__).resolve().parents[1])
if _ROOT not in sys.path:  # run from a checkout without PYTHONPATH: use this checkout
    sys.path.insert(0, _ROOT)

from mackopt.synthesis import (  # noqa: E402
    ControllerStructure,
    Requirement,
    SolverOptions,
    SynthesisProblem,
    SynthesisSolver,
)
from mackopt.synthesis.plant import resonant_band, romset_plant  # noqa: E402
from mackopt.synthesis.regions import PoleRequirement  # noqa: E402
from mackopt.synthesis.testcases import paper_weights, synthetic_noise_amplifier  # noqa: E402

DEFAULT_OUT = Path("benchmarks/results/synth_paper_size.json")
DEFAULT_FORMULATION = "eliminated"
CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
TARGET_MEDIAN_S = 5.0
TARGET_FRACTION = 0.80
TARGET_BATCH_S = 300.0
TARGET_BATCH_STARTS = 100

_LOAD0 = list(os.getloadavg()) if hasattr(os, "getloadavg") else None

#: an IPOPT iteration line (print_level 5): "  12r 1.2345678e+00 3.4e-02 ..."
_ITER_LINE = re.compile(r"^\s*(\d+)r?\s+([-+]?\d\.\d+e[-+]\d+)\s+(\d\.\d+e[-+]\d+)\s")


# ---------------------------------------------------------------------------- the problem
def paper_size_problem(
    formulation: str = DEFAULT_FORMULATION, pole_bound: float | None = None, **solver_options: Any
):
    """The paper-size synthesis problem (see the module docstring).

    ``pole_bound``: the controller's poles in ``|s| <= pole_bound * w_band`` (a
    ``controller_poles`` requirement; ``w_band`` the upper edge of the plant's resonant
    band, rad/s), as the shipped paper problems; None: no bound (the benchmark's problem).
    ``solver_options`` are passed to :class:`SolverOptions` (``max_iter``, ``ipopt``...).
    """
    rs = synthetic_noise_amplifier(n_sensors=6, setup="feedback", orders="paper", seed=0)
    _ws, wks = paper_weights(rs)
    reqs = [Requirement("h2", s, role="objective", name=f"h2:{s}") for s in rs.sensors]
    reqs += [
        Requirement("hinf", "S", role="constraint", bound=1.0, left_weight=0.5, name="hinf:S"),
        Requirement("hinf", "KS", role="constraint", bound=1.0, left_weight=wks, name="hinf:KS"),
    ]
    plant = romset_plant(rs)
    if pole_bound is not None:
        w_band = resonant_band(plant.A)[1]
        reqs.append(PoleRequirement("controller_poles", max_frequency=pole_bound * w_band))
    structure = ControllerStructure("tridiagonal", order=5, ny=1, nu=1, strictly_proper=True)
    return SynthesisProblem(
        plant=plant,
        structure=structure,
        requirements=reqs,
        combine="max",
        controller_stable=True,
        options=SolverOptions(formulation=formulation, **solver_options),
        name=f"paper_size_{formulation}",
    )


def _problem_info() -> dict:
    rs = synthetic_noise_amplifier(n_sensors=6, setup="feedback", orders="paper", seed=0)
    return {
        "rom_total_order": rs.total_order,
        "sensors": list(rs.sensors),
        "channel_plant_states": {s: rs.channel_order(s) for s in rs.sensors},
        "controller": "tridiagonal, order 5, strictly proper, stable",
        "objective": "min max_i ||z_i||_2 (6 H2 objectives)",
        "constraints": ["||0.5 S||_inf < 1", "||W_KS KS||_inf < 1"],
    }


def _converged(status: str | None) -> bool:
    return status in CONVERGED


# ---------------------------------------------------------------------------- 1-core loop
def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def one_core_loop(
    solver: SynthesisSolver, n: int, seed: int, budget_s: float | None = None
) -> list[dict]:
    """Starts 0..n-1 of the seeded batch, one after the other in this process.

    With ``budget_s``, no new start begins once the loop has run that long (at least one
    start always runs).
    """
    out = []
    t_loop = time.perf_counter()
    for k in range(n):
        if k and budget_s is not None and time.perf_counter() - t_loop >= budget_s:
            _log(f"  loop budget of {budget_s:g} s spent: starts {k + 1}..{n} not run")
            break
        t0 = time.perf_counter()
        rec: dict[str, Any] = {"start": k}
        try:
            theta0 = solver.initial_point(k, seed)
            rec["theta0"] = np.asarray(theta0).tolist()
            res = solver.solve(theta0)
            rec.update(
                status="ok",
                objective=float(res.objective),
                verified=bool(res.verified),
                ipopt_status=res.ipopt_status,
                iterations=int(res.iterations),
                grid_rounds=int(res.grid_rounds),
                time_s=float(res.time_s),
                constraints={k2: float(v) for k2, v in res.constraints.items()},
                messages=list(res.verification.messages),
                notes=list(res.notes),
                theta=np.asarray(res.theta).tolist(),
                history=res.history,
            )
        except Exception as exc:  # a failing start is a result, not a crash
            rec.update(status="error", error=f"{type(exc).__name__}: {exc}", verified=False)
            rec["time_s"] = time.perf_counter() - t0
        rec["converged"] = rec["status"] == "ok" and _converged(rec.get("ipopt_status"))
        out.append(rec)
        if rec["status"] == "ok":
            tag = "converged" if rec["converged"] else rec["ipopt_status"]
            tag += ", verified" if rec["verified"] else ", NOT verified"
            _log(
                f"  start {k + 1}/{n}: {rec['time_s']:.1f} s, {rec['iterations']} it, {tag}, "
                f"objective {rec['objective']:.6g}"
            )
        else:
            _log(f"  start {k + 1}/{n}: ERROR {rec['error']}")
    return out


def loop_summary(recs: list[dict]) -> dict:
    good = [r for r in recs if r["converged"] and r["verified"]]
    times = [r["time_s"] for r in good]
    verified = [r for r in recs if r.get("verified")]
    return {
        "starts": len(recs),
        "converged_verified": len(good),
        "fraction_converged_verified": len(good) / len(recs) if recs else float("nan"),
        "verified": len(verified),
        "errors": sum(1 for r in recs if r["status"] == "error"),
        "median_time_converged_s": statistics.median(times) if times else None,
        "median_time_all_s": statistics.median(r["time_s"] for r in recs) if recs else None,
        "best_objective": min((r["objective"] for r in verified), default=None),
    }


# ---------------------------------------------------------------------------- batch
def batch_run(problem: SynthesisProblem, n: int, seed: int, jobs: int, verbose: bool) -> dict:
    from mackopt.synthesis.multistart import ran_away, run_batch

    done = [0]

    def progress(line: str) -> None:
        done[0] += 1
        if verbose:
            _log("  " + line)
        elif done[0] % 10 == 0 or done[0] == n:
            _log(f"  batch: {done[0]}/{n} starts finished")

    res = run_batch(problem, n_starts=n, seed=seed, jobs=jobs, out_dir=None, progress=progress)
    recs = res.records
    conv = [
        r
        for r in recs
        if r.get("status") == "ok" and r.get("verified") and _converged(r.get("ipopt_status"))
    ]
    errors = [r for r in recs if r.get("status") == "error"]
    times = [r["time_s"] for r in conv if isinstance(r.get("time_s"), (int, float))]
    runaway = [r for r in recs if ran_away(r)]
    return {
        "starts": n,
        "runaway": len(runaway),
        "runaway_solve_time_s": float(sum(r.get("time_s") or 0.0 for r in runaway)),
        "records": [
            {
                "start": r.get("start"),
                "status": r.get("status"),
                "ipopt_status": r.get("ipopt_status"),
                "verified": r.get("verified"),
                "objective": r.get("objective"),
                "iterations": r.get("iterations"),
                "time_s": r.get("time_s"),
                "runaway": ran_away(r),
                "notes": r.get("notes"),
                "theta": r.get("theta"),
                "history": r.get("history"),
            }
            for r in recs
        ],
        "jobs": jobs,
        "wall_time_s": float(res.wall_time_s),
        "verified": int(res.n_verified),
        "converged_verified": len(conv),
        "fraction_converged_verified": len(conv) / n,
        "errors": len(errors),
        "error_messages": sorted({str(r.get("error")) for r in errors})[:5],
        "best_objective": res.summary.get("best_objective"),
        "median_time_converged_s": statistics.median(times) if times else None,
        "solve_time_s": res.summary.get("solve_time_s"),
    }


# ---------------------------------------------------------------------------- capped runs
def _write_json(path: Path, obj: Any) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(obj, indent=1, default=_json_default) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return repr(obj)


def child_main(formulation: str, theta_path: str, result_path: str, cap_s: float) -> int:
    """Body of the capped subprocess: build one formulation, solve one start.

    The state is written to ``result_path`` after each phase so that the parent knows how
    far it got when it has to kill the process. IPOPT's iteration table (print_level 5)
    goes to stdout, which the parent sends to a log file.
    """
    result = Path(result_path)
    t0 = time.perf_counter()
    _write_json(result, {"phase": "building", "pid": os.getpid()})
    theta0 = np.asarray(json.loads(Path(theta_path).read_text()), float)
    problem = paper_size_problem(formulation, print_level=5, ipopt={"max_wall_time": cap_s})
    solver = SynthesisSolver(problem)
    state = {
        "phase": "solving",
        "build_time_s": solver.build_time_s,
        "setup_time_s": time.perf_counter() - t0,
        "n_variables": int(solver.nx),
        "n_constraints": int(solver.ng),
        "gramian_unknowns": int(solver.n_gram_unknowns),
        "solve_started_epoch": time.time(),
    }
    _write_json(result, state)
    res = solver.solve(theta0)
    state.update(
        phase="solved",
        objective=float(res.objective),
        verified=bool(res.verified),
        ipopt_status=res.ipopt_status,
        iterations=int(res.iterations),
        grid_rounds=int(res.grid_rounds),
        time_s=float(res.time_s),
        messages=list(res.verification.messages),
    )
    _write_json(result, state)
    return 0


def _rss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _mem_available_bytes() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _parse_ipopt_log(path: Path) -> dict:
    """Iterations (summed over the solves of a start) and the last line's figures."""
    total, current, last = 0, -1, None
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        lines = []
    for line in lines:
        m = _ITER_LINE.match(line)
        if not m:
            continue
        it = int(m.group(1))
        if it < current:  # a new IPOPT solve (adaptive grid round) begins
            total += current
        current = it
        last = {"iteration": it, "objective": float(m.group(2)), "inf_pr": float(m.group(3))}
    if current > 0:
        total += current
    return {"iterations": total, "last_iteration": last}


def capped_runs(
    formulations: list[str],
    theta0: np.ndarray,
    cap_s: float,
    mem_cap_bytes: int,
    concurrent: bool,
) -> dict[str, dict]:
    """One start of each formulation, each in a subprocess killed at ``cap_s`` (wall time,
    build + solve) or when the subprocesses together use more than ``mem_cap_bytes``
    (then the largest one is killed)."""
    tmp = Path(tempfile.mkdtemp(prefix="mackopt_bench_"))
    theta_path = tmp / "theta0.json"
    theta_path.write_text(json.dumps(np.asarray(theta0).tolist()))
    env = dict(os.environ)
    env["PYTHONUNBUFFERED"] = "1"
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    out: dict[str, dict] = {}
    pending = list(formulations)
    running: dict[str, dict] = {}
    try:
        while pending or running:
            while pending and (concurrent or not running):
                form = pending.pop(0)
                res_path, log_path = tmp / f"{form}.json", tmp / f"{form}.log"
                cmd = [sys.executable, str(Path(__file__).resolve()), "--_child", form]
                cmd += ["--_theta0", str(theta_path), "--_result", str(res_path)]
                cmd += ["--_cap", str(cap_s)]
                log = log_path.open("w")
                proc = subprocess.Popen(
                    cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=root
                )
                running[form] = {
                    "proc": proc,
                    "log_fh": log,
                    "log": log_path,
                    "result": res_path,
                    "t0": time.perf_counter(),
                    "peak_rss": 0,
                    "killed": None,
                }
                _log(f"  {form}: one start, capped at {cap_s:g} s (pid {proc.pid})")
            time.sleep(0.25)
            rss = {}
            for form, run in running.items():
                if run["proc"].poll() is None:
                    rss[form] = _rss_bytes(run["proc"].pid)
                    run["peak_rss"] = max(run["peak_rss"], rss[form])
            if rss and sum(rss.values()) > mem_cap_bytes:
                big = max(rss, key=rss.get)
                running[big]["killed"] = (
                    f"memory cap: {sum(rss.values()) / 2**30:.1f} GiB in use "
                    f"> {mem_cap_bytes / 2**30:.1f} GiB"
                )
                running[big]["proc"].kill()
            for form, run in list(running.items()):
                elapsed = time.perf_counter() - run["t0"]
                if run["proc"].poll() is None and elapsed >= cap_s:
                    run["killed"] = f"wall-time cap {cap_s:g} s"
                    run["proc"].kill()
                if run["proc"].poll() is not None:
                    run["proc"].wait()
                    run["log_fh"].close()
                    out[form] = _capped_record(form, run, elapsed, cap_s)
                    del running[form]
                    _log(f"  {form}: {_capped_text(out[form])}")
    finally:
        for run in running.values():  # interrupted: do not leave children behind
            if run["proc"].poll() is None:
                run["proc"].kill()
                run["proc"].wait()
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def _capped_record(form: str, run: dict, elapsed: float, cap_s: float) -> dict:
    try:
        state = json.loads(run["result"].read_text())
    except (OSError, json.JSONDecodeError):
        state = {"phase": "starting"}
    rec: dict[str, Any] = {"formulation": form, "cap_s": cap_s, "wall_s": elapsed}
    rec.update(state)
    rec.pop("pid", None)
    rec["peak_rss_gib"] = run["peak_rss"] / 2**30
    rec["killed"] = run["killed"]
    rec["returncode"] = run["proc"].returncode
    parsed = _parse_ipopt_log(run["log"])
    log_lines = [ln for ln in run["log"].read_text(errors="replace").splitlines() if ln.strip()]
    rec["log_tail"] = log_lines[-5:]
    finished = state.get("phase") == "solved"
    rec["finished"] = finished
    rec["converged"] = bool(finished and _converged(state.get("ipopt_status")))
    if not finished:
        rec["iterations"] = parsed["iterations"]  # from the IPOPT log, up to the kill
        rec["last_iteration"] = parsed["last_iteration"]
        if state.get("phase") == "solving":
            rec["time_s"] = max(time.time() - state["solve_started_epoch"], 0.0)
            rec["time_is_lower_bound"] = True
        if run["killed"] is None:
            tail = log_lines[-3:]
            rec["error"] = " | ".join(tail) or f"exit code {run['proc'].returncode}"
    return rec


def _capped_text(rec: dict) -> str:
    phase = rec.get("phase")
    if rec["finished"]:
        tag = "converged" if rec["converged"] else str(rec.get("ipopt_status"))
        tag += ", verified" if rec.get("verified") else ", NOT verified"
        return (
            f"build {rec['build_time_s']:.1f} s, start {rec['time_s']:.1f} s, "
            f"{rec['iterations']} it, {tag}, objective {rec['objective']:.6g}"
        )
    why = rec.get("killed") or rec.get("error", "died")
    if phase == "solving":
        return (
            f"build {rec['build_time_s']:.1f} s, start not finished after {rec['time_s']:.0f} s "
            f"({rec['iterations']} it; {why})"
        )
    return f"build not finished after {rec['wall_s']:.0f} s ({why})"


def _ratio(rec: dict | None, loop: dict, default_build: float) -> dict | None:
    """Time of the capped start over the default's median per converged start.

    If the capped NLP was built, the basis is the start's solve time (a lower bound when it
    was killed). If it was not even built, the basis is build + solve on both sides, with
    the elapsed wall time as a lower bound. Without any converged default start, the
    median over all default starts stands in (flagged in ``basis``).
    """
    median = loop["median_time_converged_s"]
    what = "median per converged start"
    if not median:
        median, what = loop["median_time_all_s"], "median over ALL starts (none converged)"
    if rec is None or not median:
        return None
    if rec.get("phase") in ("solving", "solved"):
        value = rec["time_s"] / median
        basis = f"start time / default {what}"
    else:
        value = rec["wall_s"] / (default_build + median)
        basis = f"(build + start) / (default build + default {what}); build did not finish"
    return {"value": value, "lower_bound": not rec["converged"], "basis": basis}


# ---------------------------------------------------------------------------- report
def _fmt_s(v: float | None, digits: int = 2) -> str:
    return "-" if v is None else f"{v:.{digits}f} s"


def _ok(flag: bool | None) -> str:
    return "-" if flag is None else ("yes" if flag else "NO")


def report(res: dict) -> str:
    info, loop, builds = res["problem"], res["one_core"], res["build_time_s"]
    lines = []
    ch = sorted(set(info["channel_plant_states"].values()))
    lines.append(
        f"paper-size synthesis: ROM order {info['rom_total_order']}, 6 H2 channels of "
        f"{'/'.join(map(str, ch))} plant + 5 controller states, tridiagonal order-5 stable "
        "controller"
    )
    env = res["environment"]
    lines.append(
        f"host: {env['cpus']} usable cores, python {env['python']}, casadi {env['casadi']}"
        f"{'  [QUICK mode]' if res['settings']['quick'] else ''}"
    )
    load = env.get("load_average_at_start")
    if load and load[0] > 0.5:
        lines.append(
            f"WARNING: load average {load[0]:.2f} at start: other processes share the cores, "
            "timings are inflated"
        )
    st = res["settings"]
    if st.get("start_cap_s") or st.get("loop_budget_s"):
        caps = []
        if st.get("start_cap_s"):
            caps.append(f"IPOPT max_wall_time {st['start_cap_s']:g} s per solve")
        if st.get("loop_budget_s"):
            caps.append(f"no new start after {st['loop_budget_s']:g} s")
        lines.append("default-formulation starts capped: " + ", ".join(caps))
    lines.append("")
    w = 44
    lines.append(f"{'measurement':<{w}} {'value':<24} {'target':<34} met")
    lines.append("-" * (w + 24 + 34 + 6))

    def row(name: str, value: str, target: str = "", ok: str = "") -> None:
        lines.append(f"{name:<{w}} {value:<24} {target:<34} {ok}")

    for form in ("eliminated", "gramian", "gramian-full"):
        b = builds.get(form)
        if isinstance(b, (int, float)):
            row(f"build time, {form}", f"{b:.2f} s")
        else:
            capped = res["capped"].get(form, {})
            if capped:
                row(f"build time, {form}", f"> {capped['wall_s']:.0f} s (not built)")
            else:
                row(f"build time, {form}", "not measured")
    med = loop["median_time_converged_s"]
    n_run = str(loop["starts"])
    if loop.get("requested", loop["starts"]) != loop["starts"]:
        n_run += f" of {loop['requested']}"
    row(
        f"median / converged start, 1 core (N={n_run})",
        _fmt_s(med),
        f"< {TARGET_MEDIAN_S:g} s (one core)",
        _ok(None if med is None else med < TARGET_MEDIAN_S),
    )
    frac = loop["fraction_converged_verified"]
    row(
        "converged and verified, 1-core loop",
        f"{loop['converged_verified']}/{loop['starts']} ({100 * frac:.0f} %)",
        f">= {100 * TARGET_FRACTION:.0f} % converged and verified",
        _ok(frac >= TARGET_FRACTION),
    )
    bo = loop["best_objective"]
    row("best objective, 1-core loop", "-" if bo is None else f"{bo:.6g}")
    b = res.get("batch")
    if b:
        full = b["starts"] >= TARGET_BATCH_STARTS
        row(
            f"batch of {b['starts']} starts, {b['jobs']} workers: wall",
            _fmt_s(b["wall_time_s"], 1),
            f"{TARGET_BATCH_STARTS} starts < {TARGET_BATCH_S:g} s with 2 workers",
            _ok(b["wall_time_s"] < TARGET_BATCH_S) if full and b["jobs"] == 2 else "-",
        )
        row(
            "  converged and verified, batch",
            f"{b['converged_verified']}/{b['starts']} "
            f"({100 * b['fraction_converged_verified']:.0f} %)",
            f">= {100 * TARGET_FRACTION:.0f} % converged and verified",
            _ok(b["fraction_converged_verified"] >= TARGET_FRACTION),
        )
        if "runaway" in b:
            row(
                "  of which: run-away controller pole",
                f"{b['runaway']}/{b['starts']} ({b['runaway_solve_time_s']:.0f} s of "
                f"{b['solve_time_s']:.0f} s solve time)",
                "no attained optimum",
            )
        bo = b["best_objective"]
        row("  best objective, batch", "-" if bo is None else f"{bo:.6g}")
    else:
        row("batch", "skipped (--batch 0)")
    s0 = res["one_core"]["records"][0] if res["one_core"]["records"] else None
    if s0 is not None and s0["status"] == "ok":
        tag = "converged" if s0["converged"] else s0["ipopt_status"]
        row("start 0, eliminated", f"{s0['time_s']:.1f} s, {s0['iterations']} it", tag)
    for form in ("gramian-full", "gramian"):
        rec = res["capped"].get(form)
        if rec is None:
            continue
        if rec["finished"]:
            tag = "converged" if rec["converged"] else str(rec.get("ipopt_status"))
            tag += "" if rec.get("verified") else ", not verified"
            value = f"{rec['time_s']:.1f} s, {rec['iterations']} it"
        elif rec.get("phase") == "solving":
            value = f"> {rec['time_s']:.0f} s, {rec['iterations']} it"
            tag = f"killed: {rec.get('killed') or rec.get('error')}"
        else:
            value = "not built"
            tag = f"killed: {rec.get('killed') or rec.get('error')}"
        row(f"start 0, {form} (cap {rec['cap_s']:g} s)", value, tag[:34])
    for form in ("gramian-full", "gramian"):
        r = res["ratios"].get(form)
        if r is None:
            continue
        name = "straightforward" if form == "gramian-full" else "structured"
        name = f"ratio {name}/default median"
        star = " *" if "build did not finish" in r["basis"] else ""
        star += " (all-starts median)" if "ALL starts" in r["basis"] else ""
        row(
            name,
            f"{'>= ' if r['lower_bound'] else ''}{r['value']:.1f}{star}",
        )
    if any("build did not finish" in r["basis"] for r in res["ratios"].values() if r):
        lines.append("  * not built within the cap: (build + start) / (build + median), lower bd.")
    lines.append("")
    lines.append(f"total benchmark wall time {res['total_wall_s']:.0f} s; JSON: {res['out']}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- main
def _environment() -> dict:
    import casadi

    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return {
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": cpus,
        "threads_env": {v: os.environ.get(v) for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")},
        "load_average_at_start": _LOAD0,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--starts", type=int, default=10, help="1-core loop starts (default 10)")
    p.add_argument("--batch", type=int, default=100, help="batch starts, 0 skips (default 100)")
    p.add_argument("--jobs", type=int, default=2, help="batch worker processes (default 2)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    p.add_argument(
        "--full-cap-s",
        type=float,
        default=300.0,
        help="wall-time cap (build + one start) of gramian-full and gramian (default 300)",
    )
    p.add_argument(
        "--mem-cap-gb",
        type=float,
        default=None,
        help="memory cap of the capped subprocesses together (default 80 %% of available)",
    )
    p.add_argument(
        "--formulations",
        default="gramian-full,gramian",
        help="capped one-start formulations (comma-separated; '' skips them)",
    )
    p.add_argument(
        "--concurrent-caps",
        action="store_true",
        help="run the capped formulations at the same time (default with --quick)",
    )
    p.add_argument(
        "--start-cap-s",
        type=float,
        default=None,
        help="IPOPT max_wall_time of each default-formulation solve (default: none)",
    )
    p.add_argument(
        "--loop-budget-s",
        type=float,
        default=None,
        help="begin no new 1-core start after this many seconds (default: none)",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="smoke check (< 3 min): 3 starts (IPOPT capped at 20 s per solve, loop budget 60 s), "
        "no batch, capped formulations at 60 s run side by side",
    )
    p.add_argument(
        "--solver-options",
        type=json.loads,
        default={},
        metavar="JSON",
        help="extra SolverOptions of the default formulation, e.g. "
        '\'{"controller_max_frequency": 10, "max_frequency_form": "disk"}\' (a different '
        "problem: the targets are for the problem without them)",
    )
    p.add_argument(
        "--pole-bound",
        type=float,
        default=None,
        metavar="FACTOR",
        help="bound the controller's poles at FACTOR times the upper edge of the plant's "
        "resonant band (a controller_poles requirement, as the shipped paper problems with "
        "FACTOR 10; default: no bound)",
    )
    p.add_argument("--out", type=Path, default=None, help=f"JSON output (default {DEFAULT_OUT})")
    p.add_argument("-v", "--verbose", action="store_true", help="one line per batch start")
    p.add_argument("--_child", help=argparse.SUPPRESS)
    p.add_argument("--_theta0", help=argparse.SUPPRESS)
    p.add_argument("--_result", help=argparse.SUPPRESS)
    p.add_argument("--_cap", type=float, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.quick:
        args.starts, args.batch, args.full_cap_s = 3, 0, 60.0
        args.concurrent_caps = True
        args.start_cap_s = args.start_cap_s or 20.0
        args.loop_budget_s = args.loop_budget_s or 60.0
    if args.out is None:
        quick_out = DEFAULT_OUT.with_name(DEFAULT_OUT.stem + "_quick.json")
        args.out = quick_out if args.quick else DEFAULT_OUT
    if args.starts < 1:
        p.error("--starts must be at least 1")
    if args.batch < 0 or args.jobs < 1 or args.full_cap_s <= 0:
        p.error("--batch must be >= 0, --jobs >= 1 and --full-cap-s > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if args._child:
        return child_main(args._child, args._theta0, args._result, args._cap)
    t_all = time.perf_counter()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    forms = [f.strip() for f in args.formulations.split(",") if f.strip()]
    avail = _mem_available_bytes()
    if args.mem_cap_gb is not None:
        mem_cap = int(args.mem_cap_gb * 2**30)
    else:
        mem_cap = int(0.8 * avail) if avail else 16 * 2**30

    _log(f"building the default formulation ({DEFAULT_FORMULATION})")
    opts = {"ipopt": {"max_wall_time": args.start_cap_s}} if args.start_cap_s else {}
    opts.update(args.solver_options)
    if args.solver_options:
        _log(f"extra solver options (not the benchmark's problem): {args.solver_options}")
    if args.pole_bound is not None:
        _log(f"controller poles bounded at {args.pole_bound:g} x the plant's band")
    problem = paper_size_problem(DEFAULT_FORMULATION, args.pole_bound, **opts)
    solver = SynthesisSolver(problem)
    builds: dict[str, float | None] = {DEFAULT_FORMULATION: solver.build_time_s}

    _log(f"{args.starts} starts on one core (in-process loop)")
    recs = one_core_loop(solver, args.starts, args.seed, args.loop_budget_s)
    loop = loop_summary(recs)
    loop["requested"] = args.starts
    loop["records"] = recs

    batch = None
    if args.batch:
        _log(f"batch of {args.batch} starts with {args.jobs} workers (run_batch)")
        batch = batch_run(problem, args.batch, args.seed, args.jobs, args.verbose)

    capped: dict[str, dict] = {}
    if forms:
        theta0 = np.asarray(recs[0].get("theta0") or solver.initial_point(0, args.seed))
        capped = capped_runs(forms, theta0, args.full_cap_s, mem_cap, args.concurrent_caps)
        for form, rec in capped.items():
            builds[form] = rec.get("build_time_s")

    ratios = {f: _ratio(capped.get(f), loop, builds[DEFAULT_FORMULATION]) for f in forms}
    result = {
        "benchmark": "synth_paper_size",
        "problem": _problem_info(),
        "extra_solver_options": args.solver_options,
        "pole_bound_factor": args.pole_bound,
        "environment": _environment(),
        "settings": {
            "quick": args.quick,
            "starts": args.starts,
            "batch": args.batch,
            "jobs": args.jobs,
            "seed": args.seed,
            "full_cap_s": args.full_cap_s,
            "start_cap_s": args.start_cap_s,
            "loop_budget_s": args.loop_budget_s,
            "mem_cap_gib": mem_cap / 2**30,
            "concurrent_caps": args.concurrent_caps,
            "default_formulation": DEFAULT_FORMULATION,
            "converged_statuses": list(CONVERGED),
        },
        "targets": {
            "median_time_per_converged_start_s": TARGET_MEDIAN_S,
            "fraction_converged_verified": TARGET_FRACTION,
            "batch_100_starts_2_workers_wall_s": TARGET_BATCH_S,
        },
        "build_time_s": builds,
        "one_core": loop,
        "batch": batch,
        "capped": capped,
        "ratios": ratios,
        "out": str(args.out),
    }
    result["total_wall_s"] = time.perf_counter() - t_all
    _write_json(args.out, result)
    print(report(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
