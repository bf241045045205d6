"""``mackopt lst`` and ``mackopt lst-map``: local linear stability of a compressible
boundary layer from the command line (docs/flow-lst.md): the modes at one station and
frequency, and growth maps, neutral curves and N-factors over (F, x), on the similarity
layer of a case or on a computed base flow (``--base-flow DIR``).

Registered in :data:`mackopt.cli.COMMANDS` by :func:`add_lst` and :func:`add_lst_map`.
Exit status: 0 success, 1 no mode found (``lst``), 2 invalid input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mackopt.cli.common import PROG
from mackopt.cli.flow import base_operator, read_base_flow
from mackopt.errors import FlowError
from mackopt.flow.baseflow import BaseFlowConfig, SimilarityBaseFlow
from mackopt.flow.case import paper_case
from mackopt.flow.gas import AIR, te_from_t0
from mackopt.flow.stability.lst import (
    MACK,
    STOKES,
    LSTConfig,
    LSTSolver,
    lambda_from_bulk,
    lambda_from_mack,
    viscosity_convention,
)
from mackopt.flow.stability.modes import classify, converged_in_n, discrete_modes
from mackopt.flow.stability.nfactor import (
    MapConfig,
    growth_map,
    peak_frequency,
    plot_n_factors,
    plot_stability_diagram,
    unstable_band,
)
from mackopt.flow.stability.stations import ns_station_base_flow

__all__ = [
    "add_lst",
    "add_lst_map",
]


def _keyword(text: str) -> float | None:

    return {"stokes": STOKES, "mack": MACK}.get(text.strip().lower())


def _lambda_mu(text: str) -> tuple[float, str]:
    """``--lambda-mu``: 'stokes', 'mack' or a number in Mack's notation (Stokes = 0, Malik's
    setting 1.2) -> (lambda/mu in tau = mu (grad u + grad u^T) + lambda (div u) I, how)."""

    kw = _keyword(text)
    if kw is not None:
        return kw, f"--lambda-mu {text.strip().lower()}"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 'stokes', 'mack' or a number (Mack's notation), got {text!r}"
        ) from None
    return lambda_from_mack(value), f"--lambda-mu {value:g} (Mack's notation, Stokes = 0)"


def _bulk_viscosity(text: str) -> tuple[float, str]:
    """``--bulk-viscosity``: 'stokes', 'mack' or mu_b/mu -> (lambda/mu, how)."""

    kw = _keyword(text)
    if kw is not None:
        return kw, f"--bulk-viscosity {text.strip().lower()}"
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected 'stokes', 'mack' or a number mu_b/mu >= 0, got {text!r}"
        ) from None
    return lambda_from_bulk(value), f"--bulk-viscosity {value:g} (mu_b/mu)"


def _second_viscosity(args: argparse.Namespace) -> tuple[float, str]:

    if args.bulk_viscosity is not None:
        lm, how = args.bulk_viscosity
    elif args.lambda_mu is not None:
        lm, how = args.lambda_mu
    else:
        lm, how = STOKES, "default (Stokes)"
    if lm + 2.0 / 3.0 < -1e-12:
        raise FlowError(
            f"{how} gives a negative bulk viscosity mu_b/mu = {lm + 2.0 / 3.0:.4g}: "
            "--lambda-mu takes Mack's notation (Stokes = 0, Malik 1990 = 1.2), "
            "--bulk-viscosity takes mu_b/mu >= 0"
        )
    return lm, how


def add_lst(sub: Any) -> None:
    p = sub.add_parser(
        "lst",
        help="local spatial stability (LLST) eigenvalues of a similarity boundary layer",
        description=(
            "Spatial LLST of the compressible flat-plate similarity boundary layer at one "
            "station: prints the discrete Mack modes (or the mode nearest --guess) with "
            "alpha_r, alpha_i (growth when alpha_i < 0), c = omega/alpha_r and the mode "
            "label. R = sqrt(Re_x) and omega = 2 pi f L*/U_e use L* = sqrt(nu_e x/U_e); "
            "perturbations ~ exp(i(alpha x + beta z - omega t))."
        ),
    )
    p.add_argument("--mach", type=float, required=True, help="edge Mach number")
    t = p.add_mutually_exclusive_group(required=True)
    t.add_argument("--Te", type=float, help="edge temperature [K]")
    t.add_argument("--T0", type=float, help="stagnation temperature [K]")
    p.add_argument("--Pr", type=float, required=True, help="Prandtl number")
    p.add_argument("--sutherland-S", type=float, default=110.4, help="Sutherland S [K]")
    p.add_argument("--gamma", type=float, default=1.4, help="ratio of specific heats")
    p.add_argument("--Tw", type=float, help="isothermal wall temperature [K] (default adiabatic)")
    p.add_argument("--R", type=float, required=True, help="R = sqrt(Re_x)")
    p.add_argument("--omega", type=float, required=True, help="omega = 2 pi f L*/U_e")
    p.add_argument("--beta", type=float, default=0.0, help="spanwise wavenumber [1/L*]")
    p.add_argument(
        "--wall-disturbance",
        choices=("isothermal", "adiabatic"),
        default="isothermal",
        help="disturbance temperature at the wall: T'=0 (default) or dT'/dy=0",
    )
    visc = p.add_mutually_exclusive_group()
    visc.add_argument(
        "--lambda-mu",
        type=_lambda_mu,
        metavar="X",
        help="second-viscosity ratio in MACK'S NOTATION (Mack 1984, Malik 1990), where "
        "Stokes' hypothesis is 0 and Malik's setting is 1.2: X = (3/2) mu_b/mu; "
        "'stokes' (= 0, the default) and 'mack' (= 1.2) also accepted. In the stress "
        "tau = mu (grad u + grad u^T) + lambda (div u) I this is lambda/mu = 2 (X - 1)/3 "
        "(1.2 -> 2/15, 0 -> -2/3); X < 0 (negative bulk viscosity) is rejected",
    )
    visc.add_argument(
        "--bulk-viscosity",
        type=_bulk_viscosity,
        metavar="B",
        help="the same setting as bulk-viscosity ratio mu_b/mu = lambda/mu + 2/3 >= 0: "
        "'stokes' (0), 'mack' (0.8, Malik 1990) or a number",
    )
    p.add_argument("--N", type=int, default=120, help="Chebyshev intervals (default 120)")
    p.add_argument("--y-max", type=float, help="domain height [L*] (default max(40, 6 delta99))")
    p.add_argument("--guess", type=complex, help="targeted solve near this alpha, e.g. 0.25-0.002j")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(handler=_lst)


def _lst(args: argparse.Namespace) -> int:

    t0 = time.perf_counter()
    if not args.mach > 0:
        raise FlowError(f"Mach number --mach must be > 0, got {args.mach}")
    for flag, v in (("--R", args.R), ("--Pr", args.Pr), ("--gamma", args.gamma)):
        if not (np.isfinite(v) and v > 0):
            raise FlowError(f"{flag} must be finite and > 0, got {v}")
    if not args.gamma > 1:
        raise FlowError(f"--gamma (ratio of specific heats) must be > 1, got {args.gamma}")
    for flag, v in (("--Te", args.Te), ("--T0", args.T0), ("--Tw", args.Tw)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise FlowError(f"temperature {flag} must be finite and > 0 K, got {v}")
    lambda_mu, visc_how = _second_viscosity(args)
    visc = {**viscosity_convention(lambda_mu), "given_as": visc_how}
    Te = args.Te if args.Te is not None else te_from_t0(args.T0, args.mach, args.gamma)
    gas = AIR.with_(Pr=args.Pr, S=args.sutherland_S, gamma=args.gamma)
    base = SimilarityBaseFlow(BaseFlowConfig(args.mach, Te, gas, Tw=args.Tw))
    cfg = LSTConfig(
        N=args.N,
        y_max=args.y_max,
        wall_disturbance=args.wall_disturbance,
        lambda_mu=lambda_mu,
    )
    solver = LSTSolver(base, cfg)
    if args.guess is not None:
        m = solver.spatial_near(args.R, args.omega, args.guess, beta=args.beta)
        m.label = classify(m, args.mach, base.delta99)
        modes = [m]
    else:
        spec = solver.spatial_spectrum(args.R, args.omega, beta=args.beta)
        modes = discrete_modes(solver, spec)
        # polish the reported eigenvalues by Newton
        modes = [_polished(solver, m) for m in modes]
    rows = []
    for m in modes:
        conv, other = converged_in_n(solver, m)
        rows.append(
            {
                "mode": m.label,
                "alpha_r": m.alpha.real,
                "alpha_i": m.alpha.imag,
                "c": m.c,
                "growth_rate": m.growth_rate,
                "wall_pressure_abs": abs(m.wall_pressure),
                "converged_in_N": conv,
                "alpha_at_1.5N": [other.real, other.imag],
            }
        )
    doc = {
        "input": {
            "mach": args.mach,
            "Te": Te,
            "Pr": args.Pr,
            "S": args.sutherland_S,
            "gamma": args.gamma,
            "Tw": args.Tw,
            "R": args.R,
            "omega": args.omega,
            "beta": args.beta,
            "wall_disturbance": args.wall_disturbance,
            "N": args.N,
            "y_max": solver.y_max,
        },
        "bulk_viscosity": visc,
        "base_flow": {
            "Tw_Te": base.Tw_Te,
            "fpp0": base.fpp0,
            "delta_star": base.delta_star,
            "theta": base.theta,
            "delta99": base.delta99,
        },
        "conventions": "q ~ exp(i(alpha x + beta z - omega t)); growth when alpha_i < 0; "
        "lengths in L* = sqrt(nu_e x/U_e), R = sqrt(Re_x)",
        "modes": rows,
        "time_s": time.perf_counter() - t0,
    }
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"M = {args.mach:g}, Te = {Te:.5g} K, Pr = {args.Pr:g}, R = {args.R:g}, "
            f"omega = {args.omega:g}, beta = {args.beta:g} ({args.wall_disturbance} "
            f"disturbances, N = {args.N})"
        )
        print(
            f"bulk viscosity: {visc['name']} ({visc_how}): mu_b/mu = "
            f"{visc['mu_b_over_mu']:.4g}, Mack's ratio = {visc['mack_ratio']:.4g}, lambda/mu = "
            f"{visc['lambda_over_mu']:.4g} in tau = mu (grad u + grad u^T) + lambda (div u) I"
        )
        print(f"{'mode':<10} {'alpha_r':>12} {'alpha_i':>13} {'c':>8}  N-converged")
        for r in rows:
            print(
                f"{r['mode']:<10} {r['alpha_r']:12.7f} {r['alpha_i']:+13.7f} {r['c']:8.4f}  "
                f"{'yes' if r['converged_in_N'] else 'NO'}"
            )
    if not rows:
        print(f"{PROG}: no discrete Mack mode found at these conditions", file=sys.stderr)
        return 1
    return 0


def _polished(solver, m):
    try:
        p = solver.refine(m.R, float(m.omega.real), m.alpha, m.q, m.beta)
        p.label = m.label
        return p
    except Exception:  # pragma: no cover - keep the unpolished one
        return m


def add_lst_map(sub: Any) -> None:
    p = sub.add_parser(
        "lst-map",
        help="LLST stability diagram and N-factors of a flow case (paper figure 2a,b)",
        description=(
            "Growth rates -alpha_i(F, x) of the Mack modes, neutral curves and N-factors "
            "N(F, x) with their envelope, on the case's domain; writes "
            "stability_diagram.png, n_factors.png and lst_map.json to --out."
        ),
    )
    p.add_argument("--case", choices=("paper",), default="paper", help="flow case")
    p.add_argument("--out", type=Path, help="output directory (default results/lst-map-CASE)")
    p.add_argument("--jobs", type=int, default=2, help="worker processes (1: no pool)")
    p.add_argument("--n-x", type=int, default=200, help="stations (default 200)")
    p.add_argument("--n-F", type=int, default=46, help="frequencies in [0.05, 0.5] (default 46)")
    p.add_argument("--N", type=int, default=80, help="Chebyshev intervals (default 80)")
    p.add_argument(
        "--base-flow",
        type=Path,
        metavar="DIR",
        help="LLST on the computed Navier-Stokes base flow DIR/base.npz of 'mackopt flow base' "
        "(its profile at every grid column, edge-normalized; default: the similarity solution)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    p.set_defaults(handler=_lst_map)


def _station_base_flow(path: Path, case):
    """The stations of the base flow of ``mackopt flow base`` in ``path`` (DIR or file)."""

    path = path / "base.npz" if path.is_dir() else path
    if not path.exists():
        raise FlowError(f"{path}: no base flow (run 'mackopt flow base --out DIR' first)")
    prof, _case, flow_case, z, diss = read_base_flow(path)
    if flow_case != case.name:
        raise FlowError(f"{path} is a base flow of case {flow_case!r}, not {case.name!r}")
    op = base_operator(path, prof, case, z, diss)
    x = op.mesh.x
    return ns_station_base_flow(op, op.full_state(z), x[(x > 0.0) & (x <= op.mesh.config.x_useful)])


def _lst_map(args: argparse.Namespace) -> int:

    case = paper_case()
    out = args.out if args.out is not None else Path("results") / f"lst-map-{args.case}"
    out.mkdir(parents=True, exist_ok=True)
    cfg = MapConfig(n_x=args.n_x, n_F=args.n_F, N=args.N, workers=args.jobs)
    sb = None
    if args.base_flow is not None:
        sb = _station_base_flow(args.base_flow, case)
        cfg = replace(cfg, x_range=(float(sb.x[0]), float(sb.x[-1])))
    gm = growth_map(case, cfg, base_flow=sb)
    plot_stability_diagram(gm, out / "stability_diagram.png")
    plot_n_factors(gm, out / "n_factors.png")
    gm.to_json(out / "lst_map.json")
    env = gm.envelope()
    summary = {
        "case": case.name,
        "base_flow": gm.meta["base_flow"],
        "out_dir": str(out),
        "files": ["stability_diagram.png", "n_factors.png", "lst_map.json"],
        "max_envelope_N": float(env.max()),
        "x_of_max_N": float(gm.x[int(env.argmax())]),
        "second_mode_band_at_x867": unstable_band(gm, 867.2, "second"),
        "F_max_N_at_x867": peak_frequency(gm, 867.2, "N"),
        "F_max_growth_at_x867": peak_frequency(gm, 867.2, "sigma"),
        "F_max_N_at_end": peak_frequency(gm, float(gm.x[-1]), "N"),
        "wall_disturbance": case.wall_disturbance,
        "bulk_viscosity": gm.meta["bulk_viscosity"],
        "branch_jumps": gm.meta["branch_jumps"],
        "lost_points": gm.meta["lost_points"],
        "time_s": gm.meta["time_total_s"],
    }
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(
            f"LLST map of case {case.name}: {cfg.n_F} frequencies x {cfg.n_x} stations "
            f"in {summary['time_s']:.1f} s; results in {out}/"
        )
        print(
            f"  max N (envelope) = {summary['max_envelope_N']:.3f} at x = "
            f"{summary['x_of_max_N']:.1f} delta0*"
        )
        bands = ", ".join(f"{a:.3f}-{b:.3f}" for a, b in summary["second_mode_band_at_x867"])
        print(f"  second-mode unstable band at x = 867.2: F in {bands or 'none'}")
        print(
            f"  most amplified F (largest N) at x = 867.2: {summary['F_max_N_at_x867']:.3f}, "
            f"at x = {gm.x[-1]:.1f}: {summary['F_max_N_at_end']:.3f}"
        )
    if not any(lbl in ("first", "second") for lbl in gm.label.ravel()):
        print(f"{PROG}: no Mack mode tracked", file=sys.stderr)
        return 1
    return 0
