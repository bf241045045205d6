"""Design requirements (systune-like tuning goals) and the synthesis problem.

A requirement constrains or minimizes a norm of one closed-loop channel:

* ``kind="h2"``: ``||W_L G W_R||_2`` (G strictly proper in closed loop);
* ``kind="hinf"``: ``||W_L G W_R||_inf``,

with ``W_L``/``W_R`` constant gains or LTI weights (python-control StateSpace /
TransferFunction, stable, no pole on the imaginary axis). ``role="constraint"`` means the
hard bound ``norm < bound``; ``role="objective"`` means the norm enters the objective:
with ``combine="max"`` the maximum of ``weight * norm`` over objectives is minimized (an
epigraph variable), with ``combine="sum"`` the sum of ``weight * norm**2``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control
import numpy as np

from mackopt.errors import PlantError, RequirementError
from mackopt.lti import ss_matrices
from mackopt.synthesis.plant import LFTPlant
from mackopt.synthesis.regions import PoleRequirement
from mackopt.synthesis.structures import ControllerStructure

__all__ = [
    "Requirement",
    "SolverOptions",
    "SynthesisProblem",
    "RequirementError",
    "as_weight",
]


FORMULATIONS = ("gramian", "eliminated", "gramian-full")


def as_weight(W, name: str = "weight") -> control.StateSpace | None:
    """Normalize a weight: None (identity), a number, an array or an LTI system.

    LTI weights must be stable and have no pole on (or numerically at) the imaginary axis.
    """
    if W is None:
        return None
    if isinstance(W, (int, float, np.floating, np.integer)):
        return control.ss([], [], [], [[float(W)]])
    if isinstance(W, (control.TransferFunction, control.StateSpace)):
        sys = control.ss(W)
    else:
        D = np.atleast_2d(np.asarray(W, dtype=float))
        return control.ss(np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D)
    if sys.isdtime(strict=True):
        raise RequirementError(f"{name} must be a continuous-time system")
    A = np.asarray(sys.A)
    if A.size:
        ev = np.linalg.eigvals(A)
        scale = max(1.0, float(np.max(np.abs(ev))))
        on_axis = np.abs(ev.real) <= 1e-9 * scale
        if np.any(on_axis):
            raise RequirementError(
                f"{name} has a pole on the imaginary axis at s = {ev[on_axis][0]:.4g}; "
                "use a weight with poles strictly in the left half-plane"
            )
        if np.any(ev.real > 0):
            raise RequirementError(f"{name} is unstable (pole at s = {ev[ev.real > 0][0]:.4g})")
    return sys


@dataclass
class Requirement:
    """One tuning goal on a closed-loop channel (see module docstring)."""

    kind: str
    channel: str
    role: str = "objective"
    bound: float | None = None
    weight: float = 1.0
    left_weight: object = None
    right_weight: object = None
    name: str = ""

    def __post_init__(self) -> None:
        if self.kind not in ("h2", "hinf"):
            raise RequirementError(f"requirement kind must be 'h2' or 'hinf', got {self.kind!r}")
        if self.role not in ("objective", "constraint"):
            raise RequirementError(
                f"requirement role must be 'objective' or 'constraint', got {self.role!r}"
            )
        if self.role == "constraint":
            if self.bound is None:
                raise RequirementError(
                    f"constraint on channel {self.channel!r} needs a bound (norm < bound)"
                )
            if not np.isfinite(self.bound) or self.bound <= 0:
                raise RequirementError(f"bound must be positive and finite, got {self.bound}")
        if not self.weight > 0:
            raise RequirementError(f"objective weight must be positive, got {self.weight}")
        self.left_weight = as_weight(self.left_weight, f"left weight of {self.channel!r}")
        self.right_weight = as_weight(self.right_weight, f"right weight of {self.channel!r}")
        if not self.name:
            self.name = f"{self.kind}:{self.channel}"

    def weighted(self, G: control.StateSpace) -> control.StateSpace:
        """``W_L G W_R`` as a StateSpace (numeric)."""
        out = G
        if self.right_weight is not None:
            out = control.series(self.right_weight, out)
        if self.left_weight is not None:
            out = control.series(out, self.left_weight)
        return out

    def weight_response(self, omega: np.ndarray, side: str) -> np.ndarray | None:
        """Frequency response of a weight on omega: (len(omega), rows, cols) or None."""
        W = self.left_weight if side == "left" else self.right_weight
        if W is None:
            return None
        resp = np.asarray(W(1j * np.asarray(omega)))
        resp = resp.reshape(W.noutputs, W.ninputs, -1)
        return resp.transpose(2, 0, 1)


@dataclass
class SolverOptions:
    """Options of one synthesis solve.

    ``formulation``: ``"eliminated"`` (default: Gramians by Lyapunov solves inside the graph,
    adjoint gradient, second-order adjoint Hessian), ``"gramian"`` (Gramian equality
    constraints, structure-exploiting, exact Hessian) or ``"gramian-full"`` (all Gramian
    entries free: the straightforward formulation, kept as a reference).
    ``grid_points``: frequencies of the H-infinity grid (log-spaced, plus the plant's and
    weights' resonances and w = 0); ``grid_range``: (w_min, w_max) in rad/s, default from
    the plant's poles. ``adaptive_rounds``: re-solves with frequencies added where the exact
    norm exceeds a bound. ``hinf_rtol``: relative tolerance of the exact check (the grid
    bounds are tightened by it). ``tol``: IPOPT's tolerance; the solve also stops once the
    objective changes by less than ``acceptable_obj_change`` (relative) over 10 iterations
    that meet ``acceptable_tol``. ``stability_margin``: closed-loop poles must satisfy
    Re(s) < -margin (rad/s); ``controller_margin`` likewise for the controller when it must
    be stable. ``hessian``: ``"exact"`` or ``"limited-memory"``; ``slot_derivatives``: the
    constraint Jacobian's and the exact Hessian's grid and tracked-peak terms assembled from
    per-slot derivatives (default; False: CasADi's AD of the whole graph, the same values,
    slower). ``runaway_stop``: stop a cold solve once the controller's spectral radius has
    exceeded ``SynthesisSolver.RUNAWAY_FACTOR`` times the plant band for 15 iterations (at
    the first iterate with constraint violation < 1e-3), then polish it by a cold tracked
    re-solve: about twice as fast on run-away starts, at worse objectives of that valley
    (off by default; docs/synthesis.md). ``stability_guard``: the objective is NaN at trial
    points whose loop is not stable with the margins, so that IPOPT's line search never
    leaves the stabilizing set (default; :mod:`mackopt.synthesis.guard`); it also rejects
    trial points whose exact H-infinity objective norm exceeds ``guard_gap_factor`` times
    its epigraph level, and the solve goes on with that peak's frequency on the grid (at
    most ``guard_rounds`` times per start). ``rescale_rounds``: cold re-solves from a
    verified iterate whose objective fell below half the start's in a solve stopped by the
    divergence watch (the solve's scalings are those of its start). ``max_wall_time_s``:
    wall time limit of one IPOPT solve (s). ``max_wall_s``: wall time limit of one start,
    all its solves together (s; None: none): the solve under way stops at the limit and the
    start ends with its best verified iterate, with a note (results then depend on the
    machine's speed). ``start_gain_decades``: the random starts' gain scale drawn
    log-uniformly over that many decades above the small-gain scale ``0.3 / max |P22|``
    (0, the default: that scale, shrunk until the loop is stable); a start drawn above it
    that does not stabilize the loop goes through the stabilization phase from where it
    was drawn, so that high-gain controllers are reached. ``restarts``: re-solves from the
    start's initial controller when IPOPT stops without converging (``max_iter`` per cold
    solve, half of it per warm re-solve), with the local peaks of the stalled iterate added
    to the grid.
    ``controller_max_frequency``: bound (rad/s) on the controller's pole magnitudes (like
    systune's MaxFrequency); None (default) or 0: no bound. ``max_frequency_form``: how it
    is imposed: ``"box"`` (default), simple bounds on the entries of Ak (Gershgorin; cheap
    but much tighter than the disk), or ``"disk"``, the certificate
    ``rho^2 Q - Ak Q Ak' = M M'`` with ``Q = I + L L'`` (L, M lower-triangular unknowns): the
    controller's spectral radius is at most ``rho`` and the feasible set is closed, so a
    bound-limited optimum is attained (docs/synthesis.md).
    ``hinf_lift``: the controller's response on the grid as lifted unknowns
    ``X_k = (j w_k I - Ak)^-1 Bk`` (default) or by symbolic elimination.
    ``track_peaks``: per H-infinity requirement with one input or one output, the number of
    exact tracked local maxima (frequency variables with ``df/dw = 0``, ``d2f/dw2 <= 0``;
    see :mod:`mackopt.synthesis.peaks`) seeded after each solve from the exact response's
    peaks within ``track_window`` (relative) of the bound; 0 disables tracking (grid
    refinement by clusters of points only).
    """

    formulation: str = "eliminated"
    max_iter: int = 200
    max_wall_time_s: float = 120.0
    max_wall_s: float | None = None
    start_gain_decades: float = 0.0
    restarts: int = 2
    controller_max_frequency: float | None = None
    max_frequency_form: str = "box"
    hinf_lift: bool = True
    track_peaks: int = 4
    track_window: float = 0.1
    tol: float = 1e-7
    acceptable_tol: float = 1e-4
    acceptable_obj_change: float = 1e-5
    grid_points: int = 200
    grid_range: tuple[float, float] | None = None
    adaptive_rounds: int = 4
    hinf_rtol: float = 1e-3
    stability_margin: float = 0.0
    controller_margin: float = 0.0
    hessian: str = "exact"
    slot_derivatives: bool = True
    runaway_stop: bool = False
    stability_guard: bool = True
    guard_gap_factor: float = 2.0
    guard_rounds: int = 6
    rescale_rounds: int = 4
    print_level: int = 0
    ipopt: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.formulation not in FORMULATIONS:
            raise RequirementError(
                f"unknown formulation {self.formulation!r}; use one of {FORMULATIONS}"
            )
        if self.hessian not in ("exact", "limited-memory"):
            raise RequirementError("hessian must be 'exact' or 'limited-memory'")
        if self.max_frequency_form not in ("box", "disk"):
            raise RequirementError(
                f"max_frequency_form must be 'box' or 'disk', got {self.max_frequency_form!r}"
            )
        if self.track_peaks < 0:
            raise RequirementError("track_peaks must be >= 0")
        if not 0 < self.track_window < 1:
            raise RequirementError("track_window must be in (0, 1)")
        if self.grid_points < 10:
            raise RequirementError("grid_points must be at least 10")
        if not (math.isfinite(self.start_gain_decades) and 0 <= self.start_gain_decades <= 12):
            raise RequirementError(
                f"start_gain_decades must be in [0, 12], got {self.start_gain_decades!r}"
            )
        if self.max_wall_s is not None and not (
            isinstance(self.max_wall_s, (int, float))
            and not isinstance(self.max_wall_s, bool)
            and math.isfinite(self.max_wall_s)
            and self.max_wall_s > 0
        ):
            raise RequirementError(
                f"max_wall_s must be a positive number of seconds, got {self.max_wall_s!r}"
            )


@dataclass
class SynthesisProblem:
    """A structured synthesis problem: plant, controller structure, requirements.

    ``requirements`` may mix norm requirements (:class:`Requirement`) and pole-region
    requirements (:class:`~mackopt.synthesis.regions.PoleRequirement`); the latter are
    moved to ``pole_requirements``."""

    plant: LFTPlant
    structure: ControllerStructure
    requirements: list[Requirement]
    combine: str = "max"
    controller_stable: bool = False
    options: SolverOptions = field(default_factory=SolverOptions)
    name: str = "problem"
    pole_requirements: list[PoleRequirement] = field(default_factory=list)

    def __post_init__(self) -> None:
        mixed = list(self.requirements)
        self.requirements = [r for r in mixed if not isinstance(r, PoleRequirement)]
        self.pole_requirements = list(self.pole_requirements) + [
            r for r in mixed if isinstance(r, PoleRequirement)
        ]
        if self.combine not in ("max", "sum"):
            raise RequirementError(f"combine must be 'max' or 'sum', got {self.combine!r}")
        if not self.requirements:
            raise RequirementError("a synthesis problem needs at least one requirement")
        if not any(r.role == "objective" for r in self.requirements):
            raise RequirementError("a synthesis problem needs at least one objective requirement")
        p, s = self.plant, self.structure
        defects = p.stabilizability_defects()
        if defects:
            raise PlantError(
                "no controller can stabilize this plant: " + "; ".join(defects) + " (PBH test)"
            )
        if s.ny != p.ny or s.nu != p.nu:
            raise RequirementError(
                f"controller structure is {s.nu}x{s.ny} (outputs x inputs) but the plant has "
                f"nu={p.nu} actuators and ny={p.ny} measurements"
            )
        names = set()
        for r in self.requirements:
            try:
                ch = p.channel(r.channel)
            except PlantError as exc:
                raise RequirementError(str(exc)) from None
            if r.name in names:
                raise RequirementError(f"two requirements are named {r.name!r}")
            names.add(r.name)
            _check_weight_dims(r, len(ch.z_idx), len(ch.w_idx))
        for r in self.pole_requirements:
            if r.name in names:
                raise RequirementError(f"two requirements are named {r.name!r}")
            names.add(r.name)
            if r.kind == "controller_poles" and s.order == 0:
                raise RequirementError(
                    f"{r.name}: a static controller has no poles (controller_poles needs "
                    "order >= 1)"
                )
        if self.controller_stable:
            s.needs_lyapunov_certificate(True)  # raises for pid

    def channel_sizes(self, r: Requirement) -> tuple[int, int]:
        ch = self.plant.channel(r.channel)
        return len(ch.z_idx), len(ch.w_idx)


def _check_weight_dims(r: Requirement, nz: int, nw: int) -> None:
    for side, W, need in (("left", r.left_weight, nz), ("right", r.right_weight, nw)):
        if W is None:
            continue
        _, B, C, D = ss_matrices(W)
        dim_in = D.shape[1]
        dim_out = D.shape[0]
        if side == "left" and dim_in != need and not (dim_in == 1 and dim_out == 1):
            raise RequirementError(
                f"left weight of {r.name!r} takes {dim_in} inputs; channel has {need} outputs"
            )
        if side == "right" and dim_out != need and not (dim_in == 1 and dim_out == 1):
            raise RequirementError(
                f"right weight of {r.name!r} has {dim_out} outputs; channel has {need} inputs"
            )
