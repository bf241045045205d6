"""A controller judged on the full linearized Navier-Stokes model by algebra on its frequency
responses: ``responses.npz`` of :mod:`mackopt.flow.ns.sweep` plus any LTI
controller, no solver.

Conventions
-----------
* ``omega`` in ``U_inf/delta0*`` (the paper's F), perturbations ``~ exp(i omega t)``; the data
  ``T(i omega)`` (layout ``(n_omega, n_out, n_in)``) has inputs ``w`` (disturbance B_w) and
  ``u`` (actuator B_u) and outputs ``y_ff``, ``y_fb`` (estimation sensors), ``z1..z6`` and
  ``probe<k>`` (wall-pressure probes at ``probe_x``).
* **Positive feedback** ``u = K y_m`` with the measurement ``y_m = y + n`` (sensor noise
  ``n``), the convention of :mod:`mackopt.synthesis.plant`; ``K`` maps ``y`` to ``u``.
* ``feedback``: ``y = y_fb`` (downstream of the actuator), ``S = (I - T_yu K)^-1``,
  ``T^c_zw = T_zw + T_zu K S T_yw`` at every output row (exact for the linear model).
  Stability: generalized Nyquist criterion on ``L = T_yu K`` (:mod:`mackopt.analysis.nyquist`)
  with 0 unstable plant poles (the flow is globally stable; ``plant_unstable`` otherwise) and
  the controller's unstable poles from its eigenvalues.
* ``feedforward``: ``y = y_ff`` (upstream of the actuator) is taken blind to ``u``: ``S = I``,
  ``T^c_zw = T_zw + T_zu K T_yw``; with a stable plant the loop is stable **iff K is stable**.
  The small upstream ``T_{y_ff u}`` of the data is used only for the "true loop" check
  (Nyquist of the feedback loop through ``y_ff``), reported alongside.

Measured per output row ``z`` (sensors and probes), all on the grid, so band-limited to
``[omega_0, omega_1]`` of the data:

* local H2 norm ``||T_zw||_2 = ((1/pi) int |T_zw(i omega)|^2 d omega)^{1/2}`` by the trapezoid
  rule, without (``h2_open``) and with control (``h2_closed``): the r.m.s. of ``z`` for a
  unit white disturbance ``w`` (two-sided PSD 1 per rad/s), counted over the grid band only;
* local H-infinity ``max_omega |T_zw(i omega)|`` on the grid (a lower bound of the norm);
* **N-factor saving** ``dN(z) = ln( max_omega |T_zw| / max_omega |T^c_zw| )``: since an
  N-factor is ``ln`` of an amplitude ratio, the controller lowers the N-factor of the most
  amplified frequency at ``z`` by ``dN`` (positive: saving; the two maxima may sit at different
  frequencies); ``|.|`` is the 2-norm over the disturbance inputs;
* ``S`` and ``KS`` (``n -> y_m``, ``n -> u``): largest singular value on the grid, peak and
  frequency.

PSDs: **two-sided, per rad/s**, given on ``omega >= 0``, so a variance is
``(1/pi) int_0^inf Phi d omega``. ``w`` is unit white noise (``Phi_w = 1``, as in the H2 norm);
the sensor noise ``n`` is white of r.m.s. ``noise_rms`` **band-limited to**
``|omega| <= noise_band`` (default: the last grid frequency), ``Phi_n = pi noise_rms^2 /
noise_band``. Then ``y_m = S (T_yw w + n)``, ``u = K S (T_yw w + n)`` (feedforward ``S = I``),
``Phi_y = |S T_yw|^2 + |S|^2 Phi_n``, ``Phi_u = |KS T_yw|^2 + |KS|^2 Phi_n`` (parts from ``w``
and from ``n`` reported), the open-loop ``Phi_y0 = |T_yw|^2 + Phi_n``, and the noise part of
each ``z``, ``|T_zu K S|^2 Phi_n``. Band variances over the grid.

An unstable loop is reported as such (``stable`` False, ``meaningful`` False) and none of its
closed-loop values are given (None/NaN); when the data cannot decide (``stable`` None, e.g. a
grid that does not reach where the loop gain is small), the closed-loop values are computed
but flagged not meaningful, with the reasons.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import control
import numpy as np
from scipy.integrate import trapezoid

from mackopt._npz import write_npz_atomic
from mackopt._plot import finish, panels
from mackopt.analysis.closedloop import evaluate_frequency_response, noise_psd
from mackopt.analysis.nyquist import NyquistResult, count_rhp_poles, nyquist_stability, plot_nyquist
from mackopt.errors import ClosedLoopError, FlowError
from mackopt.flow.ns.forcing import PAPER_BU, PAPER_SENSORS
from mackopt.formats.controller import load_controller
from mackopt.formats.responses import load_responses
from mackopt.jsonio import write_json_atomic
from mackopt.synthesis.verify import jsonable

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "MEASUREMENTS",
    "FlowBlocks",
    "FlowEvaluation",
    "flow_blocks",
    "evaluate_responses",
    "evaluate_file",
    "write_evaluation",
    "plot_h2_along_x",
]

MEASUREMENTS = {"feedback": "y_fb", "feedforward": "y_ff"}
"""The estimation sensor of each set-up in ``responses.npz``."""


# ---------------------------------------------------------------------------- controller


# ---------------------------------------------------------------------------- data
@dataclass
class FlowBlocks:
    """The blocks of ``responses.npz`` for one set-up (arrays ``(n_omega, rows, cols)``):
    ``Tzw, Tzu`` for every performance row ``z`` (``names``, positions ``x`` [delta0*], NaN
    where unknown, ``is_probe``), ``Tyw, Tyu`` of the measurement ``y``; ``Tyu_other``: the
    response of the other estimation sensor to ``u`` (None if absent)."""

    setup: str
    omegas: np.ndarray
    y: str
    names: list[str]
    x: np.ndarray
    is_probe: np.ndarray
    Tzw: np.ndarray
    Tzu: np.ndarray
    Tyw: np.ndarray
    Tyu: np.ndarray
    w: list[str]
    u: list[str]
    case: str = ""
    profile: str = ""


def flow_blocks(
    resp: dict,
    setup: str = "feedback",
    y: str | None = None,
    u: tuple[str, ...] = ("u",),
    positions: dict[str, float] | None = None,
) -> FlowBlocks:
    """Split a :func:`~mackopt.formats.responses.load_responses` dict for ``setup``: measurement
    ``y`` (default :data:`MEASUREMENTS`), actuators ``u``, disturbances = the other inputs,
    performance rows = every output but the estimation sensors ``y_ff``, ``y_fb`` (and ``y``).
    ``positions``: x of named sensors [delta0*] (default: the sweep's ``sensor_x``; for older
    files of case 'paper', the paper's positions);
    probes take ``probe_x``."""
    if setup not in MEASUREMENTS:
        raise FlowError(f"setup must be 'feedback' or 'feedforward', got {setup!r}")
    for key in ("omegas", "T", "outputs", "inputs"):
        if key not in resp:
            raise FlowError(f"the responses have no {key!r} (not a responses.npz of the sweep)")
    om = np.asarray(resp["omegas"], dtype=float)
    T = np.asarray(resp["T"], dtype=complex)
    outs, ins = list(resp["outputs"]), list(resp["inputs"])
    if T.ndim != 3 or T.shape != (om.size, len(outs), len(ins)):
        raise FlowError(
            f"the responses' T has shape {T.shape}, expected (n_omega, n_out, n_in) = "
            f"({om.size}, {len(outs)}, {len(ins)})"
        )
    if om.size < 2:
        raise FlowError(f"the responses hold {om.size} frequency: at least 2 are needed")
    y = MEASUREMENTS[setup] if y is None else y
    if y not in outs:
        raise FlowError(
            f"the responses have no measurement {y!r} for the {setup} set-up; outputs: {outs}"
        )
    missing = [s for s in u if s not in ins]
    if missing:
        raise FlowError(f"the responses have no actuator input(s) {missing}; inputs: {ins}")
    w = [s for s in ins if s not in u]
    if not w:
        raise FlowError(f"the responses have no disturbance input (inputs {ins})")
    skip = set(MEASUREMENTS.values()) | {y}
    z = [s for s in outs if s not in skip]
    if not z:
        raise FlowError(f"the responses have no performance output (outputs {outs})")
    iz, iy = [outs.index(s) for s in z], outs.index(y)
    iw, iu = [ins.index(s) for s in w], [ins.index(s) for s in u]
    if positions is None and "sensor_x" in resp:
        names = list(resp.get("sensor_names", []))
        positions = dict(zip(names, np.ravel(resp["sensor_x"]), strict=True))
    if positions is None:
        # responses written before the sweep stored sensor positions
        positions = dict(PAPER_SENSORS) if str(resp.get("case", "")) == "paper" else {}
    probe_x = np.asarray(resp.get("probe_x", np.zeros(0)), dtype=float).ravel()
    x = np.full(len(z), np.nan)
    is_probe = np.zeros(len(z), dtype=bool)
    for k, s in enumerate(z):
        if s.startswith("probe") and s[5:].isdigit() and int(s[5:]) < probe_x.size:
            x[k], is_probe[k] = probe_x[int(s[5:])], True
        elif s in positions:
            x[k] = float(positions[s])
    return FlowBlocks(
        setup=setup,
        omegas=om,
        y=y,
        names=z,
        x=x,
        is_probe=is_probe,
        Tzw=T[:, iz][:, :, iw],
        Tzu=T[:, iz][:, :, iu],
        Tyw=T[:, [iy]][:, :, iw],
        Tyu=T[:, [iy]][:, :, iu],
        w=w,
        u=list(u),
        case=str(resp.get("case", "")),
        profile=str(resp.get("profile", "")),
    )


# ---------------------------------------------------------------------------- evaluation


@dataclass
class FlowEvaluation:
    """Outcome of :func:`evaluate_responses` (module docstring for the definitions).

    Per performance row (``names``, ``x``): ``h2_open``, ``h2_closed``, ``h2_ratio``,
    ``hinf_open``/``hinf_closed`` with their frequencies, ``n_factor_saving``. Grid peaks
    of ``S``/``KS``; ``stable`` (True/False/None = undetermined) from ``stability``
    (feedback Nyquist) or the controller's poles (feedforward); ``true_loop``: Nyquist of
    the feedforward controller through the small measured ``T_{y_ff u}`` (feedforward
    only). PSD arrays ``(n_omega,)``, two-sided per rad/s. Closed-loop values are NaN when
    the loop is unstable."""

    setup: str
    y: str
    omegas: np.ndarray
    names: list[str]
    x: np.ndarray
    is_probe: np.ndarray
    controller_order: int
    controller_unstable: int
    controller_max_real: float
    stable: bool | None
    stability: NyquistResult | None
    true_loop: NyquistResult | None
    h2_open: np.ndarray
    h2_closed: np.ndarray
    h2_ratio: np.ndarray
    hinf_open: np.ndarray
    hinf_open_frequency: np.ndarray
    hinf_closed: np.ndarray
    hinf_closed_frequency: np.ndarray
    n_factor_saving: np.ndarray
    peak_S: float
    peak_S_frequency: float
    peak_KS: float
    peak_KS_frequency: float
    T_open: np.ndarray
    T_closed: np.ndarray
    S: np.ndarray
    KS: np.ndarray
    noise_rms: float
    noise_band: float
    noise_psd: float
    psd: dict[str, np.ndarray]
    rms: dict[str, float]
    rms_z_noise: np.ndarray
    case: str = ""
    profile: str = ""
    messages: list[str] = field(default_factory=list)

    @property
    def meaningful(self) -> bool:
        """Whether the closed-loop values mean anything: the loop is known to be stable."""
        return self.stable is True

    def verdict(self) -> str:
        return {True: "stable", False: "UNSTABLE", None: "stability undetermined"}[self.stable]

    def to_dict(self) -> dict:
        """JSON-able summary (closed-loop values None when the loop is unstable)."""
        cl = self.stable is not False

        def c(v):
            return v if cl else None

        rows = []
        for k, s in enumerate(self.names):
            rows.append(
                {
                    "name": s,
                    "x": self.x[k],
                    "probe": bool(self.is_probe[k]),
                    "h2_open": self.h2_open[k],
                    "h2_closed": c(self.h2_closed[k]),
                    "h2_ratio": c(self.h2_ratio[k]),
                    "hinf_open": self.hinf_open[k],
                    "hinf_open_frequency": self.hinf_open_frequency[k],
                    "hinf_closed": c(self.hinf_closed[k]),
                    "hinf_closed_frequency": c(self.hinf_closed_frequency[k]),
                    "n_factor_saving": c(self.n_factor_saving[k]),
                    "rms_z_noise": c(self.rms_z_noise[k]),
                }
            )
        d = {
            "setup": self.setup,
            "measurement": self.y,
            "case": self.case,
            "profile": self.profile,
            "conventions": {
                "omega": "U_inf/delta0* (= F)",
                "feedback": "positive, u = K (y + n)",
                "psd": "two-sided, per rad/s, on omega >= 0: variance = (1/pi) int Phi d omega",
                "h2": "local, band-limited to the grid: ((1/pi) int |T|^2 d omega)^(1/2)",
                "n_factor_saving": "ln(max_omega |T_zw| / max_omega |T^c_zw|)",
            },
            "grid": {
                "n": int(self.omegas.size),
                "omega_min": self.omegas[0],
                "omega_max": self.omegas[-1],
            },
            "controller": {
                "order": self.controller_order,
                "unstable_poles": self.controller_unstable,
                "max_real": self.controller_max_real,
            },
            "verdict": self.verdict(),
            "stable": self.stable,
            "meaningful": self.meaningful,
            "stability": self.stability.to_dict() if self.stability is not None else None,
            "true_loop": self.true_loop.to_dict() if self.true_loop is not None else None,
            "outputs": rows,
            "peak_S": c(self.peak_S),
            "peak_S_frequency": c(self.peak_S_frequency),
            "peak_KS": c(self.peak_KS),
            "peak_KS_frequency": c(self.peak_KS_frequency),
            "noise": {"rms": self.noise_rms, "band": self.noise_band, "psd": self.noise_psd},
            "rms": {k: (v if (cl or k.endswith("_open")) else None) for k, v in self.rms.items()},
            "psd": {k: (v if (cl or k.endswith("_open")) else None) for k, v in self.psd.items()},
            "omegas": self.omegas,
            "messages": self.messages,
        }
        return jsonable(d)

    def summary(self) -> str:
        lines = [
            f"{self.setup} (y = {self.y}), controller of order {self.controller_order} "
            f"({self.controller_unstable} unstable pole(s)): {self.verdict()}"
        ]
        if self.stability is not None:
            lines.append("  " + self.stability.summary().replace("\n", "\n  "))
        if self.true_loop is not None:
            lines.append(f"  true loop through y_ff: {self.true_loop.verdict()}")
        if self.stable is False:
            lines.append("  closed-loop values not reported (unstable loop)")
        else:
            tag = "" if self.meaningful else " [valid only if the loop is stable]"
            lines.append(
                f"  peak |S| = {self.peak_S:.4g} at F = {self.peak_S_frequency:.4g}, peak |KS| "
                f"= {self.peak_KS:.4g} at F = {self.peak_KS_frequency:.4g}{tag}"
            )
            for k, s in enumerate(self.names):
                if self.is_probe[k]:
                    continue
                lines.append(
                    f"  {s:>6}: H2 {self.h2_open[k]:.4g} -> {self.h2_closed[k]:.4g} (ratio "
                    f"{self.h2_ratio[k]:.3f}), peak {self.hinf_open[k]:.4g} -> "
                    f"{self.hinf_closed[k]:.4g}, dN = {self.n_factor_saving[k]:+.3f}{tag}"
                )
            if self.is_probe.any():
                p = self.is_probe
                r, dn = self.h2_ratio[p], self.n_factor_saving[p]
                lines.append(
                    f"  {int(p.sum())} probes: H2 ratio {np.nanmin(r):.3f}..{np.nanmax(r):.3f}, "
                    f"dN {np.nanmin(dn):+.3f}..{np.nanmax(dn):+.3f}"
                )
        lines += [f"  {m}" for m in self.messages]
        return "\n".join(lines)


def _row_peak(om: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    mag = np.sqrt(np.sum(np.abs(T) ** 2, axis=2))  # (n_omega, rows): 2-norm over the inputs
    k = np.argmax(mag, axis=0)
    return mag[k, np.arange(mag.shape[1])], om[k]


def _band_rms(om: np.ndarray, psd: np.ndarray) -> float:
    return float(np.sqrt(max(trapezoid(psd, om) / np.pi, 0.0)))


def evaluate_responses(
    blocks: FlowBlocks | dict,
    K,
    setup: str = "feedback",
    noise_rms: float = 0.0,
    noise_band: float | None = None,
    plant_unstable: int = 0,
    **nyquist_options: Any,
) -> FlowEvaluation:
    """Evaluate ``u = K (y + n)`` (positive feedback) on the full model's responses.

    ``blocks``: :class:`FlowBlocks` or a ``load_responses`` dict (split by
    :func:`flow_blocks` for ``setup``); ``K``: python-control system ``y -> u`` (continuous
    time, time unit ``delta0*/U_inf``); ``noise_rms``: r.m.s. of the white sensor noise,
    band-limited to ``|omega| <= noise_band`` (default the last grid frequency, in
    ``U_inf/delta0*``); ``plant_unstable``: the plant's unstable poles (0: globally stable
    flow); ``nyquist_options``: ``max_phase_step``, ``end_gain``, ``zero_tol`` of
    :func:`~mackopt.analysis.nyquist.nyquist_winding`. See the module docstring.
    """
    fb = flow_blocks(blocks, setup) if isinstance(blocks, dict) else blocks
    if fb.setup != setup:
        raise FlowError(f"the blocks are for the {fb.setup} set-up, not {setup}")
    if not (np.isfinite(noise_rms) and noise_rms >= 0):
        raise FlowError(f"the noise r.m.s. must be finite and >= 0, got {noise_rms}")
    om = fb.omegas
    band = float(om[-1]) if noise_band is None else float(noise_band)
    if not (np.isfinite(band) and band > 0):
        raise FlowError(f"the noise band must be > 0, got {noise_band}")
    try:
        Ks = control.ss(K) if not np.isscalar(K) else control.ss([], [], [], [[float(K)]])
    except Exception as exc:
        raise FlowError(f"the controller is not a linear system: {exc}") from None
    ny, nu = fb.Tyw.shape[1], fb.Tzu.shape[2]
    if Ks.ninputs != ny or Ks.noutputs != nu:
        raise FlowError(
            f"the controller has {Ks.ninputs} input(s) and {Ks.noutputs} output(s); the "
            f"{setup} set-up has {ny} measurement ({fb.y}) and {nu} actuator(s) ({fb.u}): K "
            "maps y to u"
        )
    if Ks.isdtime(strict=True):
        raise FlowError("the controller must be continuous time (time unit delta0*/U_inf)")
    try:
        fr = evaluate_frequency_response(
            om,
            fb.Tzw,
            fb.Tzu,
            fb.Tyw,
            fb.Tyu,
            Ks,
            setup,
            stability=True,
            plant_unstable=plant_unstable,
            **nyquist_options,
        )
    except ClosedLoopError as exc:
        raise FlowError(str(exc)) from None
    k_rhp, _, k_mr = count_rhp_poles(Ks)
    msgs = list(fr.messages)
    true_loop = None
    if setup == "feedforward" and np.any(fb.Tyu != 0):
        try:
            true_loop = nyquist_stability(om, fb.Tyu, Ks, plant_unstable, **nyquist_options)
            msgs.append(
                f"true loop (with the measured T_{fb.y},u, ||.|| <= "
                f"{np.abs(fb.Tyu).max():.3g} on the grid): {true_loop.verdict()}"
            )
        except Exception as exc:  # pragma: no cover - informative only
            msgs.append(f"true-loop check failed: {exc}")
    stable = fr.stable
    nan = np.nan
    Tc = fr.T_closed if stable is not False else np.full_like(fr.T_closed, nan)
    h2c = fr.h2_closed if stable is not False else np.full_like(fr.h2_closed, nan)
    hio, fio = _row_peak(om, fb.Tzw)
    hic, fic = _row_peak(om, fr.T_closed)
    with np.errstate(divide="ignore", invalid="ignore"):
        dN = np.log(hio / hic)
        ratio = h2c / fr.h2_open
    if stable is False:
        hic, fic, dN = (np.full_like(hio, nan) for _ in range(3))
    # PSDs (two-sided, per rad/s), band-limited white sensor noise
    phi_n, Pn = noise_psd(om, noise_rms, band)
    S, KS = fr.S, fr.KS
    sq = lambda M: np.sum(np.abs(M) ** 2, axis=2)[:, 0]  # noqa: E731  first row, all columns
    psd = {
        "y_open": sq(fb.Tyw) + Pn,
        "y_from_w_open": sq(fb.Tyw),
        "y_from_w": sq(S @ fb.Tyw),
        "y_from_n": sq(S) * Pn,
        "u_from_w": sq(KS @ fb.Tyw),
        "u_from_n": sq(KS) * Pn,
    }
    psd["y"] = psd["y_from_w"] + psd["y_from_n"]
    psd["u"] = psd["u_from_w"] + psd["u_from_n"]
    rms = {k: _band_rms(om, v) for k, v in psd.items()}
    rms["n_open"] = _band_rms(om, Pn)
    zn = np.sum(np.abs(fb.Tzu @ KS) ** 2, axis=2) * Pn[:, None]  # (n_omega, nz)
    rms_zn = np.sqrt(np.maximum(trapezoid(zn, om, axis=0) / np.pi, 0.0))
    if stable is False:
        psd = {k: (v if k.endswith("_open") else v * nan) for k, v in psd.items()}
        rms = {k: (v if k.endswith("_open") else nan) for k, v in rms.items()}
        rms_zn = rms_zn * nan
    return FlowEvaluation(
        setup=setup,
        y=fb.y,
        omegas=om,
        names=fb.names,
        x=fb.x,
        is_probe=fb.is_probe,
        controller_order=int(Ks.nstates),
        controller_unstable=int(k_rhp),
        controller_max_real=float(k_mr),
        stable=stable,
        stability=fr.stability,
        true_loop=true_loop,
        h2_open=fr.h2_open,
        h2_closed=h2c,
        h2_ratio=ratio,
        hinf_open=hio,
        hinf_open_frequency=fio,
        hinf_closed=hic,
        hinf_closed_frequency=fic,
        n_factor_saving=dN,
        peak_S=fr.peak_S if stable is not False else nan,
        peak_S_frequency=fr.peak_S_frequency if stable is not False else nan,
        peak_KS=fr.peak_KS if stable is not False else nan,
        peak_KS_frequency=fr.peak_KS_frequency if stable is not False else nan,
        T_open=fb.Tzw,
        T_closed=Tc,
        S=S,
        KS=KS,
        noise_rms=float(noise_rms),
        noise_band=band,
        noise_psd=float(phi_n),
        psd=psd,
        rms=rms,
        rms_z_noise=rms_zn,
        case=fb.case,
        profile=fb.profile,
        messages=msgs,
    )


# ---------------------------------------------------------------------------- output


def _plot_h2(ev: FlowEvaluation, path: Path | None = None, *, ax: Axes | None = None) -> Figure:
    return plot_h2_along_x({"": ev}, path, ax=ax)


def plot_h2_along_x(
    evaluations: dict[str, FlowEvaluation],
    path: str | Path | None = None,
    x_label: str = "x [delta0*]",
    reference: str = "z1",
    *,
    ax: Axes | None = None,
) -> Figure:
    """The local H2 norm along x with and without control (the paper's figure 8c).

    ``evaluations``: label -> :class:`FlowEvaluation` on the same responses (the
    uncontrolled curve is the first one's; an empty label reads "with control"); every curve
    is divided by the uncontrolled local H2 at ``reference`` (default ``z1``; else the first
    output). Probes are lines, named sensors dots; the closed-loop curve of an unstable loop
    is left out and an undetermined one is marked in the legend. ``x_label``: the unit of
    the positions (``x`` [delta0*] for the flow; output index when positions are unknown).
    ``ax``: one Axes to draw into (default: a new figure); ``path``: the PNG to write (None:
    none). Returns the figure (:mod:`mackopt._plot`)."""
    evs = list(evaluations.items())
    ev = evs[0][1]
    ref_k = ev.names.index(reference) if reference in ev.names else 0
    ref = ev.h2_open[ref_k]
    has_x = np.all(np.isfinite(ev.x))
    xs = ev.x if has_x else np.arange(len(ev.names), dtype=float)
    fig, (ax,), own = panels(ax, what="plot_h2_along_x", figsize=(7, 4))
    for sel, style, lab in ((ev.is_probe, "-", "probes"), (~ev.is_probe, "o", "sensors")):
        if not sel.any():
            continue
        o = np.argsort(xs[sel])
        ax.plot(
            xs[sel][o],
            ev.h2_open[sel][o] / ref,
            "k" + style,
            ms=5,
            lw=1.2,
            label=f"without control ({lab})",
        )
        for i, (name, e) in enumerate(evs):
            if e.stable is False:
                continue
            who = f"with {name}" if name else "with control"
            tag = "" if e.meaningful else f", {e.verdict()}"
            ax.plot(
                xs[sel][o],
                e.h2_closed[sel][o] / ref,
                f"C{(3 + i) % 10}" + style,
                ms=5,
                lw=1.2,
                label=f"{who} ({lab}{tag})",
            )
    ax.set_yscale("log")
    ax.set_xlabel(x_label if has_x else "output index")
    ax.set_ylabel(f"local H2 / uncontrolled H2 at {ev.names[ref_k]}")
    if len(evs) == 1:
        tag = "" if ev.meaningful else f" ({ev.verdict()})"
    else:
        tag = "".join(f", {n}: {e.verdict()}" for n, e in evs)
    ax.set_title(f"local H2 norm along x, {ev.setup} (y = {ev.y}){tag}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return finish(fig, own, path, dpi=110)


def _plot_map(
    ev: FlowEvaluation, path: Path | None = None, *, ax: Sequence[Axes] | Axes | None = None
) -> Figure:
    """|T_zw(x, F)| of the probes: two Axes (without, with control), one when the loop is
    unstable."""
    p = ev.is_probe
    xp = ev.x[p]
    o = np.argsort(xp)
    maps = [("without control", ev.T_open)]
    if ev.stable is not False:
        maps.append(("with control", ev.T_closed))
    fig, axs, own = panels(
        ax, len(maps), 1, len(maps), what="_plot_map", figsize=(6 * len(maps), 4)
    )
    mags = [np.sqrt(np.sum(np.abs(T[:, p]) ** 2, axis=2))[:, o] for _, T in maps]
    vmax = max(float(np.nanmax(m)) for m in mags)
    vmin = vmax * 1e-4
    for ax, (lab, _), m in zip(axs, maps, mags, strict=True):
        c = ax.pcolormesh(
            xp[o],
            ev.omegas,
            np.log10(np.maximum(m, vmin)),
            shading="auto",
            vmin=np.log10(vmin),
            vmax=np.log10(vmax),
            cmap="viridis",
        )
        fig.colorbar(c, ax=ax, label="log10 |T_zw|")
        if xp.min() <= PAPER_BU.x0 <= xp.max():  # the actuator of the paper's case
            ax.axvline(PAPER_BU.x0, color="w", ls=":", lw=1)
        ax.set_xlabel("x [delta0*]")
        ax.set_ylabel("F")
        ax.set_title(f"|T_zw(x, F)| {lab}", fontsize=9)
    return finish(fig, own, path, dpi=110)


def _plot_s_ks(
    ev: FlowEvaluation, path: Path | None = None, *, ax: Sequence[Axes] | None = None
) -> Figure:
    """Largest singular value of S and of KS on the grid: two Axes (|S|, |KS|)."""
    fig, axs, own = panels(ax, 2, what="_plot_s_ks", figsize=(6, 5), sharex=True)
    for ax, M, lab in ((axs[0], ev.S, "|S|"), (axs[1], ev.KS, "|KS|")):
        sv = np.linalg.svd(M, compute_uv=False)[:, 0]
        ax.semilogy(ev.omegas, sv, "C0-")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axs[1].set_xlabel("F = omega delta0*/U_inf")
    axs[0].set_title(f"{ev.setup} (y = {ev.y}): {ev.verdict()}", fontsize=9)
    return finish(fig, own, path, dpi=110)


def _plot_psd(ev: FlowEvaluation, path: Path | None = None, *, ax: Axes | None = None) -> Figure:
    fig, (ax,), own = panels(ax, what="_plot_psd", figsize=(6, 4))
    ax.semilogy(ev.omegas, ev.psd["y_open"], "k--", label=f"{ev.y} without control")
    if ev.stable is not False:
        ax.semilogy(ev.omegas, ev.psd["y"], "C0-", label=f"{ev.y} (measured) with control")
        ax.semilogy(ev.omegas, ev.psd["u"], "C3-", label="u")
    ax.set_xlabel("F = omega delta0*/U_inf")
    ax.set_ylabel("PSD (two-sided, per rad/s)")
    ax.set_title(f"white w (PSD 1) and sensor noise r.m.s. {ev.noise_rms:g}", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return finish(fig, own, path, dpi=110)


def write_evaluation(ev: FlowEvaluation, out: str | Path, extra: dict | None = None) -> dict:
    """Write ``evaluate.json`` (``ev.to_dict()`` plus ``extra``), ``evaluate.npz`` (omegas,
    names, x, T_open, T_closed, S, KS, PSDs) and the PNGs ``h2_along_x.png``, ``s_ks.png``,
    ``psd.png``, ``tzw_map.png`` (when there are >= 2 probes) and ``nyquist.png``
    (feedback) into ``out``; returns the JSON document (with ``files``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = ["evaluate.json", "evaluate.npz", "h2_along_x.png", "s_ks.png", "psd.png"]
    _plot_h2(ev, out / "h2_along_x.png")
    _plot_s_ks(ev, out / "s_ks.png")
    _plot_psd(ev, out / "psd.png")
    if int(ev.is_probe.sum()) >= 2 and np.all(np.isfinite(ev.x[ev.is_probe])):
        _plot_map(ev, out / "tzw_map.png")
        files.append("tzw_map.png")
    if ev.stability is not None:
        plot_nyquist(ev.stability, out / "nyquist.png")
        files.append("nyquist.png")
    write_npz_atomic(
        out / "evaluate.npz",
        {
            "omegas": ev.omegas,
            "names": np.array(ev.names),
            "x": ev.x,
            "is_probe": ev.is_probe,
            "T_open": ev.T_open,
            "T_closed": ev.T_closed,
            "S": ev.S,
            "KS": ev.KS,
            **{f"psd_{k}": v for k, v in ev.psd.items()},
            "setup": ev.setup,
            "stable": np.array(-1 if ev.stable is None else int(ev.stable)),
        },
    )
    doc = ev.to_dict()
    doc.update(extra or {})
    doc["files"] = files
    write_json_atomic(out / "evaluate.json", doc)
    return doc


def evaluate_file(
    responses: str | Path,
    controller: str | Path,
    setup: str = "feedback",
    noise_rms: float = 0.0,
    noise_band: float | None = None,
    plant_unstable: int = 0,
    **nyquist_options: Any,
) -> FlowEvaluation:
    """:func:`evaluate_responses` of a ``responses.npz`` and a controller file
    (:func:`load_controller`); errors name the file and the problem."""
    rp = Path(responses)
    if not rp.exists():
        raise FlowError(
            f"responses file {rp}: no such file (run `mackopt flow responses` first, or give "
            "--responses PATH)"
        )
    resp = load_responses(rp)  # every array checked; errors name the file and the key
    K, _ = load_controller(controller)
    return evaluate_responses(
        flow_blocks(resp, setup),
        K,
        setup,
        noise_rms,
        noise_band,
        plant_unstable,
        **nyquist_options,
    )
