"""R.m.s. perturbation fields of a controlled flow by algebra on stored state responses:
the field responses ``q_w(i omega)``, ``q_u(i omega)`` written by
``run_sweep(..., fields=True)`` (:mod:`mackopt.flow.ns.sweep`) plus any LTI controller, no
solver.

Conventions
-----------
* ``omega`` in ``U_inf/delta0*`` (= F), perturbations ``~ exp(i omega t)``; **positive
  feedback** ``u = K y_m``, ``y_m = y + n`` (sensor noise ``n``), as in
  :mod:`mackopt.analysis.flowdata`.
* Field responses: ``q_w = F (i omega I - A)^-1 B_w``, ``q_u = F (i omega I - A)^-1 B_u`` with
  ``F`` the field map of the sweep (:class:`~mackopt.flow.ns.sweep.FieldMap`: for the flow the
  primitive perturbations ``rho', u', v', T'`` in free-stream units, from the
  conservative-to-primitive Jacobian of :mod:`mackopt.flow.ns.resolvent`), on a tensor sub-grid
  ``(x, y)`` [delta0*] of the mesh (every k-th point when the sweep used a stride).
* Closed loop at each frequency (exact for the linear model):
  ``q^c_w = q_w + q_u K S T_yw`` (response to ``w``), ``q^c_n = q_u K S`` (response to the
  sensor noise), ``S = (I - T_yu K)^-1`` (feedback, ``y = y_fb``) or ``S = I``
  (feedforward, ``y = y_ff`` taken blind to ``u``); ``K S`` is the ``KS`` of
  :func:`~mackopt.analysis.flowdata.evaluate_responses`, which also decides stability.
* PSDs as in :mod:`mackopt.analysis.flowdata`: **two-sided, per rad/s, on omega >= 0**, a
  variance is ``(1/pi) int_0^inf Phi d omega``; ``w`` unit white (``Phi_w = 1``); the sensor
  noise white of r.m.s. ``noise_rms`` band-limited to ``|omega| <= noise_band``
  (:func:`~mackopt.analysis.closedloop.noise_psd`). Then, per point and variable,
  ``var_open = (1/pi) int |q_w|^2``, ``var_w = (1/pi) int |q^c_w|^2``,
  ``var_n = (1/pi) int |q^c_n|^2 Phi_n`` (``|.|^2`` summed over the inputs), the r.m.s.
  with control ``sqrt(var_w + var_n)``. The integrals are the trapezoid rule **over the
  frequency grid only** ``[omega_0, omega_1]``: band-limited r.m.s. values; the parts below
  ``omega_0`` and above ``omega_1`` are missing (a grid that does not reach where the
  responses have decayed underestimates the r.m.s.).
* ``max_y``: the largest r.m.s. over the sub-grid's y at each x (the paper's figures 11(c),
  13(c) show ``max_y u'_rms`` along x).

An unstable loop has no closed-loop fields (NaN); an undetermined one has them computed but
flagged (``meaningful`` False), as in :mod:`mackopt.analysis.flowdata`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mackopt._npz import NpzCheck, write_npz_atomic
from mackopt._plot import finish, panels
from mackopt.analysis.closedloop import noise_psd
from mackopt.analysis.flowdata import FlowBlocks, FlowEvaluation, evaluate_responses, flow_blocks
from mackopt.errors import FlowError
from mackopt.flow.ns.forcing import PAPER_BU
from mackopt.flow.ns.sweep import FIELDS, FREQ_DIR
from mackopt.formats.controller import load_controller
from mackopt.formats.responses import load_responses
from mackopt.jsonio import write_json_atomic

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "FieldSweep",
    "FieldEvaluation",
    "load_fields",
    "frequency_weights",
    "closed_loop_fields",
    "evaluate_fields",
    "evaluate_fields_file",
    "write_fields",
]


# ---------------------------------------------------------------------------- data
@dataclass
class FieldSweep:
    """The stored field responses of a sweep directory, read one frequency at a time.

    ``omegas`` [U_inf/delta0*] (sorted), ``x`` (n_x,), ``y`` (n_y,) [delta0*] of the sub-grid,
    ``variables`` (e.g. ``rho, u, v, T``), ``inputs`` (``w``, ``u``), ``stride`` (kx, ky),
    ``fingerprint`` of the field map, ``model_fingerprint`` (that of ``responses.npz``),
    ``files``: one ``freq/q_<omega>.npz`` per frequency."""

    directory: Path
    omegas: np.ndarray
    x: np.ndarray
    y: np.ndarray
    variables: list[str]
    inputs: list[str]
    stride: tuple[int, int]
    fingerprint: str
    model_fingerprint: str
    files: list[Path]

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """``(n_x, n_y, n_vars, n_in)`` of one frequency."""
        return self.x.size, self.y.size, len(self.variables), len(self.inputs)

    @property
    def bytes_per_frequency(self) -> int:
        """Size of one frequency's field array (complex128)."""
        return int(np.prod(self.shape)) * 16

    def response(self, k: int) -> np.ndarray:
        """The field responses at ``omegas[k]``: complex (n_x, n_y, n_vars, n_in), the
        response of each variable at each point to each input (unit input amplitude)."""
        f = self.files[k]
        check = NpzCheck.read(f, FlowError, "field file")
        check.keys(("fingerprint", "omega", "q"))
        if check.text("fingerprint") != self.fingerprint:
            raise FlowError(f"{f} belongs to another field map (fingerprint mismatch)")
        omega = check.scalar("omega")
        if abs(omega - self.omegas[k]) > 1e-12 * self.omegas[k]:
            raise FlowError(f"{f} holds omega = {omega}, not {self.omegas[k]}")
        return check.complex("q", shape=self.shape)

    def index(self, omega: float) -> int:
        """Index of ``omega`` in :attr:`omegas` (relative tolerance 1e-12); FlowError if absent."""
        k = int(np.argmin(np.abs(self.omegas - omega)))
        if abs(self.omegas[k] - omega) > 1e-12 * max(abs(omega), 1e-300):
            raise FlowError(f"no stored fields at omega = {omega}")
        return k


def load_fields(path: str | Path) -> FieldSweep:
    """The :class:`FieldSweep` of a sweep directory, or of the directory of its
    ``responses.npz`` (``path`` may be either, or ``fields.npz`` itself). Raises
    :class:`FlowError` when the sweep was run without fields."""
    p = Path(path)
    d = p if p.is_dir() else p.parent
    idx = d / FIELDS
    if not idx.exists():
        raise FlowError(
            f"{d} holds no field responses ({FIELDS} missing): the sweep was run without "
            "fields; rerun it with `mackopt flow responses --fields` (run_sweep(..., "
            "fields=True)) on the same --out: the frequencies are recomputed with their fields"
        )
    check = NpzCheck.read(idx, FlowError, "field index")
    check.keys(("omegas", "files", "x", "y", "variables", "inputs", "stride", "fingerprint"))
    omegas = check.real("omegas", ndim=1, minimum=0.0)
    if omegas.size < 1 or np.any(np.diff(omegas) <= 0):
        raise check.fail("omegas", "must be a non-empty, strictly increasing grid")
    names = check.names("files", length=omegas.size)
    files = [d / FREQ_DIR / f for f in names]
    missing = [str(f) for f in files if not f.exists()]
    if missing:
        raise FlowError(
            f"{idx}: field files missing: {missing[:3]}{' ...' if len(missing) > 3 else ''}"
        )
    stride = check.real("stride", ndim=1, minimum=1.0)
    return FieldSweep(
        directory=d,
        omegas=omegas,
        x=check.real("x", ndim=1),
        y=check.real("y", ndim=1),
        variables=check.names("variables"),
        inputs=check.names("inputs"),
        stride=tuple(int(s) for s in stride),
        fingerprint=check.text("fingerprint"),
        model_fingerprint=check.text("model_fingerprint", ""),
        files=files,
    )


def frequency_weights(omegas) -> np.ndarray:
    """Trapezoid weights of the grid ``omegas`` (so ``sum w f`` equals
    ``scipy.integrate.trapezoid(f, omegas)``)."""
    om = np.asarray(omegas, dtype=float)
    w = np.zeros(om.size)
    d = np.diff(om)
    w[:-1] += 0.5 * d
    w[1:] += 0.5 * d
    return w


def closed_loop_fields(
    q: np.ndarray, iw: list[int], iu: list[int], KS: np.ndarray, Tyw: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """At one frequency: ``q^c_w = q_w + q_u (K S) T_yw`` and ``q^c_n = q_u (K S)`` from the
    field responses ``q`` (..., n_in) (inputs ``iw`` = disturbances, ``iu`` = actuators),
    ``KS`` (n_u, n_y) and ``T_yw`` (n_y, n_w) of the set-up; shapes (..., n_w), (..., n_y)."""
    qw, qu = q[..., iw], q[..., iu]
    return qw + qu @ (KS @ Tyw), qu @ KS


# ---------------------------------------------------------------------------- evaluation
@dataclass
class FieldEvaluation:
    """R.m.s. fields (module docstring for the definitions), arrays (n_x, n_y, n_vars) on the
    sub-grid ``x``, ``y`` [delta0*]: ``rms_open`` (no control, from ``w``), ``rms_w`` (with
    control, from ``w``: nominal sensors), ``rms_n`` (with control, from the sensor noise),
    :attr:`rms_closed` = ``sqrt(rms_w^2 + rms_n^2)``; NaN with control when the loop is
    unstable. ``band``: the frequency band of the quadrature."""

    setup: str
    y_name: str
    omegas: np.ndarray
    x: np.ndarray
    y: np.ndarray
    variables: list[str]
    stride: tuple[int, int]
    stable: bool | None
    noise_rms: float
    noise_band: float
    rms_open: np.ndarray
    rms_w: np.ndarray
    rms_n: np.ndarray
    case: str = ""
    profile: str = ""
    messages: list[str] = field(default_factory=list)

    @property
    def meaningful(self) -> bool:
        """Whether the closed-loop fields mean anything: the loop is known to be stable."""
        return self.stable is True

    @property
    def band(self) -> tuple[float, float]:
        return float(self.omegas[0]), float(self.omegas[-1])

    @property
    def rms_closed(self) -> np.ndarray:
        """R.m.s. with control, from ``w`` and the sensor noise (independent)."""
        return np.sqrt(self.rms_w**2 + self.rms_n**2)

    def rms(self, var: str, which: str = "closed") -> np.ndarray:
        """(n_x, n_y) r.m.s. of ``var`` (``u``, ``T``, ...); ``which``: ``open``, ``w``
        (with control, nominal sensors), ``n`` (noise part) or ``closed`` (total)."""
        if var not in self.variables:
            raise FlowError(f"no field variable {var!r}; stored: {self.variables}")
        arr = {"open": self.rms_open, "w": self.rms_w, "n": self.rms_n}.get(which)
        if which == "closed":
            arr = self.rms_closed
        if arr is None:
            raise FlowError(f"which must be open, w, n or closed, got {which!r}")
        return arr[:, :, self.variables.index(var)]

    def max_y(self, var: str, which: str = "closed") -> tuple[np.ndarray, np.ndarray]:
        """``max_y`` of the r.m.s. of ``var`` at each x (n_x,) and the y where it is reached."""
        f = self.rms(var, which)
        if np.all(np.isnan(f)):
            return np.full(self.x.size, np.nan), np.full(self.x.size, np.nan)
        k = np.nanargmax(np.where(np.isnan(f), -np.inf, f), axis=1)
        return f[np.arange(self.x.size), k], self.y[k]

    def to_dict(self) -> dict:
        """JSON-able summary: conventions, grid, and per variable ``max_y`` along x without
        and with control (None when the loop is unstable), the field maxima and ratios."""

        def lst(a):
            return [None if not np.isfinite(v) else float(v) for v in np.ravel(a)]

        cl = self.stable is not False
        per = {}
        for v in self.variables:
            mo, yo = self.max_y(v, "open")
            mw, _ = self.max_y(v, "w")
            mc, yc = self.max_y(v, "closed")
            d = {
                "max_y_open": lst(mo),
                "y_of_max_open": lst(yo),
                "peak_open": float(mo.max()),
                "x_peak_open": float(self.x[int(np.argmax(mo))]),
            }
            if cl:
                d.update(
                    {
                        "max_y_w": lst(mw),
                        "max_y_closed": lst(mc),
                        "y_of_max_closed": lst(yc),
                        "peak_closed": float(np.nanmax(mc)),
                        "x_peak_closed": float(self.x[int(np.nanargmax(mc))]),
                        "ratio_at_last_x": float(mc[-1] / mo[-1]) if mo[-1] > 0 else None,
                        "ratio_of_peaks": float(np.nanmax(mc) / mo.max()) if mo.max() > 0 else None,
                    }
                )
            per[v] = d
        return {
            "setup": self.setup,
            "measurement": self.y_name,
            "case": self.case,
            "profile": self.profile,
            "stable": self.stable,
            "meaningful": self.meaningful,
            "noise_rms": self.noise_rms,
            "noise_band": self.noise_band,
            "conventions": {
                "fields": "primitive perturbations in free-stream units (rho_inf, U_inf, T_inf)",
                "closed_loop": "q^c = q_w + q_u K S T_yw (feedback; feedforward S = I), noise "
                "part q_u K S n; u = K (y + n), positive feedback",
                "psd": "two-sided, per rad/s, on omega >= 0: variance = (1/pi) int Phi d omega",
                "rms": "trapezoid over the frequency grid only (band-limited): "
                "sqrt((1/pi) int_band |q|^2 Phi d omega), w unit white",
                "max_y": "largest r.m.s. over the sub-grid's y at each x",
            },
            "band": list(self.band),
            "n_omega": int(self.omegas.size),
            "grid": {
                "n_x": int(self.x.size),
                "n_y": int(self.y.size),
                "stride": list(self.stride),
                "x": lst(self.x),
                "y_range": [float(self.y.min()), float(self.y.max())],
            },
            "variables": per,
            "messages": list(self.messages),
        }


def evaluate_fields(
    fs: FieldSweep, ev: FlowEvaluation, fb: FlowBlocks, fingerprint: str | None = None
) -> FieldEvaluation:
    """R.m.s. fields without and with the controller of the evaluation ``ev`` (of
    :func:`~mackopt.analysis.flowdata.evaluate_responses` on the blocks ``fb`` of the same
    responses): one frequency of ``fs`` in memory at a time. ``fingerprint``: that of the
    responses, checked against the fields' model fingerprint when given. Raises
    :class:`FlowError` when a grid frequency has no stored fields or the inputs differ."""
    if fingerprint is not None and fingerprint != fs.model_fingerprint:
        raise FlowError(
            f"the fields in {fs.directory} belong to another model than the responses "
            f"(fingerprint {fs.model_fingerprint[:12]} vs {fingerprint[:12]})"
        )
    om = np.asarray(ev.omegas, dtype=float)
    if om.size != fb.omegas.size or np.any(om != fb.omegas):
        raise FlowError("the evaluation and the blocks are on different frequency grids")
    ks = []
    missing = []
    for w in om:
        k = int(np.argmin(np.abs(fs.omegas - w)))
        if abs(fs.omegas[k] - w) > 1e-12 * w:
            missing.append(float(w))
        ks.append(k)
    if missing:
        raise FlowError(
            f"{len(missing)} of the {om.size} frequencies of the responses have no stored "
            f"fields (e.g. F = {missing[:3]}): rerun `mackopt flow responses --fields` with "
            "the same frequencies"
        )
    names = [*fb.w, *fb.u]
    absent = [s for s in names if s not in fs.inputs]
    if absent:
        raise FlowError(f"the stored fields have no input(s) {absent}; inputs: {fs.inputs}")
    iw = [fs.inputs.index(s) for s in fb.w]
    iu = [fs.inputs.index(s) for s in fb.u]
    _, Pn = noise_psd(om, ev.noise_rms, ev.noise_band)
    wq = frequency_weights(om) / np.pi
    nx, ny, nv, _ = fs.shape
    acc_o, acc_w, acc_n = (np.zeros((nx, ny, nv)) for _ in range(3))
    sq = lambda a: np.sum(a.real**2 + a.imag**2, axis=-1)  # noqa: E731
    for j, k in enumerate(ks):
        q = fs.response(k)
        qcw, qcn = closed_loop_fields(q, iw, iu, ev.KS[j], fb.Tyw[j])
        acc_o += wq[j] * sq(q[..., iw])
        acc_w += wq[j] * sq(qcw)
        if Pn[j] > 0:
            acc_n += (wq[j] * Pn[j]) * sq(qcn)
    rw, rn = np.sqrt(acc_w), np.sqrt(acc_n)
    if ev.stable is False:
        rw, rn = rw * np.nan, rn * np.nan
    msgs = [f"r.m.s. over the grid band F in [{om[0]:.4g}, {om[-1]:.4g}] only"]
    if ev.stable is None:
        msgs.append(
            "stability undetermined: the closed-loop fields are valid only if the loop is stable"
        )
    return FieldEvaluation(
        setup=ev.setup,
        y_name=ev.y,
        omegas=om,
        x=fs.x,
        y=fs.y,
        variables=fs.variables,
        stride=fs.stride,
        stable=ev.stable,
        noise_rms=ev.noise_rms,
        noise_band=ev.noise_band,
        rms_open=np.sqrt(acc_o),
        rms_w=rw,
        rms_n=rn,
        case=ev.case,
        profile=ev.profile,
        messages=msgs,
    )


def evaluate_fields_file(
    responses: str | Path,
    controller: str | Path,
    setup: str = "feedback",
    noise_rms: float = 0.0,
    noise_band: float | None = None,
    plant_unstable: int = 0,
    **nyquist_options: Any,
) -> tuple[FlowEvaluation, FieldEvaluation]:
    """:func:`~mackopt.analysis.flowdata.evaluate_responses` of a ``responses.npz`` and a
    controller file, and :func:`evaluate_fields` on the fields stored next to it; errors name
    the problem (no responses, no fields, a controller of the wrong size, ...)."""
    rp = Path(responses)
    if not rp.exists():
        raise FlowError(
            f"responses file {rp}: no such file (run `mackopt flow responses --fields` first, "
            "or give --responses PATH)"
        )
    try:
        resp = load_responses(rp)
    except (OSError, ValueError, KeyError) as exc:
        raise FlowError(f"responses file {rp}: not a responses.npz ({exc})") from None
    fs = load_fields(rp)
    K, _ = load_controller(controller)
    fb = flow_blocks(resp, setup)
    ev = evaluate_responses(fb, K, setup, noise_rms, noise_band, plant_unstable, **nyquist_options)
    return ev, evaluate_fields(fs, ev, fb, resp.get("fingerprint"))


# ---------------------------------------------------------------------------- output


def _actuator_line(ax, fe: FieldEvaluation) -> None:
    if fe.case == "paper" and fe.x.min() <= PAPER_BU.x0 <= fe.x.max():
        ax.axvline(PAPER_BU.x0, color="0.5", ls=":", lw=1)


def plot_rms_max_y(
    fe: FieldEvaluation,
    path: str | Path | None = None,
    variables: Sequence[str] = ("u", "T"),
    *,
    ax: Sequence[Axes] | Axes | None = None,
) -> Figure:
    """``max_y`` of the r.m.s. of each of ``variables`` along x [delta0*]: without control,
    with control (nominal sensors: from ``w`` only) and, with sensor noise, with control and
    noise (the paper's figures 11(c), 13(c)).

    ``ax``: one Axes per variable of ``variables`` that ``fe`` stores, in that order
    (default: a new figure, one row each); ``path``: the PNG to write (None: none). Returns
    the figure (:mod:`mackopt._plot`)."""
    vs = [v for v in variables if v in fe.variables]
    fig, axs, own = panels(
        ax, len(vs), what="plot_rms_max_y", figsize=(7, 2.8 * len(vs) + 0.4), sharex=True
    )
    for ax, v in zip(axs, vs, strict=True):
        ax.semilogy(fe.x, fe.max_y(v, "open")[0], "k-", lw=1.3, label="without control")
        if fe.stable is not False:
            tag = "" if fe.meaningful else " (stability undetermined)"
            ax.semilogy(
                fe.x,
                fe.max_y(v, "w")[0],
                "C3-",
                lw=1.3,
                label=f"with control, nominal sensors{tag}",
            )
            if fe.noise_rms > 0:
                lab = f"with control, sensor noise r.m.s. {fe.noise_rms:g}{tag}"
                ax.semilogy(fe.x, fe.max_y(v, "closed")[0], "C1--", lw=1.3, label=lab)
        _actuator_line(ax, fe)
        ax.set_ylabel(f"max_y {v}'_rms")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    axs[-1].set_xlabel("x [delta0*]")
    lo, hi = fe.band
    bad = "" if fe.stable is not False else ": UNSTABLE loop"
    title = f"{fe.setup} (y = {fe.y_name}), band F in [{lo:.3g}, {hi:.3g}]{bad}"
    axs[0].set_title(title, fontsize=9)
    return finish(fig, own, path, dpi=110)


def plot_rms_map(
    fe: FieldEvaluation,
    path: str | Path | None = None,
    var: str = "u",
    *,
    ax: Sequence[Axes] | Axes | None = None,
) -> Figure:
    """The r.m.s. field of ``var`` over (x, y) [delta0*], log10, without and with control
    (total, with the sensor noise), one colour scale.

    ``ax``: two Axes (without control, with control), one when the loop is unstable
    (``fe.stable is False``) (default: a new figure, one row each); ``path``: the PNG to
    write (None: none). Returns the figure (:mod:`mackopt._plot`)."""
    maps = [("without control", fe.rms(var, "open"))]
    if fe.stable is not False:
        maps.append(
            (
                "with control" + (f", noise r.m.s. {fe.noise_rms:g}" if fe.noise_rms else ""),
                fe.rms(var, "closed"),
            )
        )
    vmax = max(float(np.nanmax(m)) for _, m in maps)
    vmax = vmax if vmax > 0 else 1.0
    vmin = vmax * 1e-4
    fig, axs, own = panels(ax, len(maps), what="plot_rms_map", figsize=(8, 2.6 * len(maps) + 0.3))
    for ax, (lab, m) in zip(axs, maps, strict=True):
        c = ax.pcolormesh(
            fe.x,
            fe.y,
            np.log10(np.maximum(m, vmin)).T,
            shading="auto",
            vmin=np.log10(vmin),
            vmax=np.log10(vmax),
            cmap="viridis",
        )
        fig.colorbar(c, ax=ax, label=f"log10 {var}'_rms")
        _actuator_line(ax, fe)
        ax.set_ylabel("y [delta0*]")
        ax.set_title(f"{var}'_rms {lab}", fontsize=9)
    axs[-1].set_xlabel("x [delta0*]")
    return finish(fig, own, path, dpi=110)


def write_fields(fe: FieldEvaluation, out: str | Path, extra: dict | None = None) -> dict:
    """Write ``fields.json`` (:meth:`FieldEvaluation.to_dict` plus ``extra``),
    ``fields_rms.npz`` (x, y, variables, rms_open, rms_w, rms_n, rms_closed),
    ``rms_max_y.png`` (:func:`plot_rms_max_y`) and ``u_rms_map.png`` (:func:`plot_rms_map`,
    when ``u`` is stored) into ``out``; returns the JSON document (with ``files``)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = ["fields.json", "fields_rms.npz", "rms_max_y.png"]
    plot_rms_max_y(fe, out / "rms_max_y.png")
    if "u" in fe.variables:
        plot_rms_map(fe, out / "u_rms_map.png", "u")
        files.append("u_rms_map.png")
    write_npz_atomic(
        out / "fields_rms.npz",
        {
            "x": fe.x,
            "y": fe.y,
            "variables": np.array(fe.variables),
            "omegas": fe.omegas,
            "rms_open": fe.rms_open,
            "rms_w": fe.rms_w,
            "rms_n": fe.rms_n,
            "rms_closed": fe.rms_closed,
            "setup": fe.setup,
            "noise_rms": fe.noise_rms,
        },
    )
    doc = fe.to_dict()
    doc.update(extra or {})
    doc["files"] = files
    write_json_atomic(out / "fields.json", doc)
    return doc
