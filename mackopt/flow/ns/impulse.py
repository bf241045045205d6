"""Impulse responses of the linear flow model for identification, resumable, and what they
give: DATA files for ``mackopt ident`` (both set-ups) and dense frequency responses.

One Crank-Nicolson run (:func:`~mackopt.flow.ns.timestep.impulse_responses`, one step per
sample, ``h = dt``) of both inputs ``w`` (B_w) and ``u`` (B_u) to every sensor and probe of a
:class:`~mackopt.flow.ns.sweep.SweepModel`. The samples are exact samples of the discrete system
``(G, B, C)``, ``G = (I - hA/2)^-1 (I + hA/2)``, the bilinear (Tustin) image of the
continuous model; :func:`~mackopt.flow.ns.timestep.bilinear_samples` turns them into the
sequence whose z-transform is ``T(s)`` at ``s = (2/dt)(z - 1)/(z + 1)``. Hence:

* the DATA files hold those sequences with ``sampling = "bilinear"``: ERA plus the Tustin
  inverse identify the continuous transfer functions with no time-step error, whatever the
  step (a step far above the CFL limit is fine: CN is A-stable). The dead time removed from
  ``T_zu``/``T_zy`` is then the all-pass ``((1 - s dt/2)/(1 + s dt/2))^k`` instead of
  ``e^{-s k dt}``: both have modulus 1 and are common to the two transfer functions of a
  performance sensor, so no norm of ``z`` changes;
* :func:`frequency_responses` evaluates ``T(i omega)`` at any frequency below
  ``pi/dt`` by the transform at the pre-warped frequency ``theta = (2/dt) atan(omega dt/2)``,
  exact but for the part of the response beyond the record (reported as the tail ratio).

Files in ``DIR/impulse/``: ``state.npz`` (checkpoint: sample, state, samples so far; the run
resumes from it), ``impulse.npz`` (raw CN samples ``Y[out, in, k]``, names, positions),
``data-feedback.npz`` (y = y_fb) and ``data-feedforward.npz`` (y = y_ff), z = z1..z6.
Time in ``delta0*/U_inf``, omega in ``U_inf/delta0*`` (= F).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mackopt._npz import NpzCheck, one_line, write_npz_atomic
from mackopt._progress import Progress, reporter
from mackopt.errors import FlowError
from mackopt.flow.ns.sweep import SweepModel
from mackopt.flow.ns.timestep import bilinear_samples, impulse_responses
from mackopt.formats.identdata import IdentData
from mackopt.formats.responses import save_responses as _save_frd
from mackopt.records import check_versions, set_aside, software_versions

__all__ = [
    "run_impulse",
    "load_impulse",
    "impulse_ident_data",
    "frequency_responses",
    "tail_ratio",
    "SETUP_SENSORS",
]

IMPULSE_DIR = "impulse"
STATE = "state.npz"
RESULT = "impulse.npz"
SETUP_SENSORS = {"feedback": "y_fb", "feedforward": "y_ff"}

logger = logging.getLogger(__name__)


def _save(path: Path, **arrays: Any) -> None:
    write_npz_atomic(path, arrays)


def load_checkpoint(path: str | Path, n: int, n_out: int, n_in: int) -> dict[str, Any]:
    """The checkpoint ``state.npz`` of an impulse run, checked against the model.

    Parameters
    ----------
    path
        The checkpoint.
    n, n_out, n_in
        The model's numbers of unknowns, outputs and inputs.

    Returns
    -------
    dict
        ``meta`` (the run's description, a dict), ``k`` (the last sample done), ``q``
        (the real state ``(n, n_in)`` of the last sample) and ``Y`` (the samples so far,
        ``(n_out, n_in, k + 1)`` at least).

    Raises
    ------
    FlowError
        One line naming the file and the key (unreadable, missing key, wrong dtype or
        shape, NaN or infinite values); delete the file to start the run afresh.
    """
    check = NpzCheck.read(path, FlowError, "impulse checkpoint")
    check.keys(("k", "q", "Y", "meta"))
    try:
        meta = json.loads(check.text("meta"))
    except json.JSONDecodeError as exc:
        raise check.fail("meta", f"is not JSON text ({one_line(exc)})") from None
    if not isinstance(meta, dict) or not {"fingerprint", "dt"} <= set(meta):
        raise check.fail("meta", "must be a JSON object with 'fingerprint' and 'dt'")
    k = check.integer("k", minimum=0)
    q = check.real("q", shape=(n, n_in))
    Y = check.real("Y", ndim=3)
    if Y.shape[:2] != (n_out, n_in) or Y.shape[2] <= k:
        raise check.fail(
            "Y", f"has shape {Y.shape}, expected ({n_out}, {n_in}, > {k}) at sample {k}"
        )
    return {"meta": meta, "k": k, "q": q, "Y": Y}


def run_impulse(
    model: SweepModel,
    dt: float,
    n_samples: int,
    out: str | Path,
    checkpoint_every: int = 100,
    log: Callable[[str], None] | None = None,
    ordering: str = "NATURAL",
    fresh: bool = False,
    resume_anyway: bool = False,
) -> Path:
    """CN impulse responses of ``model`` (inputs w, u; all outputs), ``n_samples`` samples
    ``dt`` apart, into ``out/impulse/impulse.npz``; resumes from ``out/impulse/state.npz``
    when it belongs to the same model (fingerprint), ``dt`` and input set, checkpointing every
    ``checkpoint_every`` samples. Log lines to ``log`` if given, else to the logger
    ``mackopt.flow.ns.impulse`` at INFO (``log=False``: none); the progress of the steps
    (every 100 samples at most, with the elapsed time and an estimate of the time left):
    ``"  CN sample ..."`` lines to ``log``, else the ``"CN step ..."`` lines of the logger
    ``mackopt.flow.ns.timestep``. Both files carry the software versions
    (:func:`mackopt.records.software_versions`): resuming or reading back a run of other
    versions raises :class:`~mackopt.errors.StaleRecordsError` unless ``resume_anyway``;
    ``fresh`` discards both files first; an unreadable file is set aside (``*.corrupt``)
    with a warning and the run starts from the last good state. Returns the path of
    ``impulse.npz``."""
    if fresh and resume_anyway:
        raise FlowError("--fresh and --resume-anyway exclude each other")
    say = reporter(log, logger)
    d = Path(out) / IMPULSE_DIR
    d.mkdir(parents=True, exist_ok=True)
    fp = model.fingerprint()
    versions = software_versions()
    meta = {
        "fingerprint": fp,
        "dt": float(dt),
        "scheme": "crank-nicolson",
        "substeps": 1,
        "case": model.case,
        "profile": model.profile,
        "inputs": model.inputs,
        "outputs": model.outputs,
        "probe_x": model.probe_x.tolist(),
        "sensor_x": model.sensor_x,
        "n": int(model.A.shape[0]),
        "versions": versions,
    }
    done = d / RESULT
    spath = d / STATE
    if fresh:
        for f in (done, spath):
            f.unlink(missing_ok=True)
        say(f"starting afresh in {d} (--fresh): its earlier records are removed")
    if done.exists():
        prev = _read_checked(done, say, load_impulse)
        if (
            prev is not None
            and prev["fingerprint"] == fp
            and prev["dt"] == dt
            and prev["Y"].shape[-1] >= n_samples
        ):
            old = json.loads(str(prev["meta"])).get("versions") if "meta" in prev else None
            check_versions(done, old, versions, resume_anyway=resume_anyway, log=say)
            say(f"impulse responses read from {done}")
            return done
    resume = None
    n_state, n_out, n_in = int(model.A.shape[0]), len(model.outputs), len(model.inputs)
    s = (
        _read_checked(spath, say, lambda p: load_checkpoint(p, n_state, n_out, n_in))
        if spath.exists()
        else None
    )
    if s is not None:
        m = s["meta"]
        if m["fingerprint"] == fp and m["dt"] == float(dt) and s["k"] < n_samples:
            check_versions(spath, m.get("versions"), versions, resume_anyway=resume_anyway, log=say)
            resume = (s["k"], s["q"], s["Y"])
            say(f"resuming the impulse run at sample {resume[0]} from {spath}")
        else:
            say(f"{spath} belongs to another model or dt: starting afresh")

    def checkpoint(k: int, q: np.ndarray, Y: np.ndarray) -> None:
        _save(spath, k=k, q=q, Y=Y, meta=json.dumps(meta))
        say(f"  checkpoint at sample {k}/{n_samples - 1} (t = {k * dt:g})")

    t0 = time.perf_counter()
    last = [t0]
    k0 = resume[0] if resume is not None else 0
    prog = Progress(n_samples - 1 - k0, start=t0)

    def progress(k: int, n: int, y: np.ndarray) -> None:
        since = time.perf_counter() - last[0]
        say(
            f"  CN sample {k}/{n - 1} (t = {k * dt:g}): max|y| = {np.abs(y).max():.3e}, "
            f"{since:.1f} s since the last line; {prog.update(k - k0)}"
        )
        last[0] = time.perf_counter()

    say(
        f"CN impulse run: n = {model.A.shape[0]}, dt = h = {dt:g}, {n_samples} samples, "
        f"{len(model.outputs)} outputs x {len(model.inputs)} inputs"
    )
    every = max(1, min(100, checkpoint_every or 100))
    res = impulse_responses(
        model.A,
        model.B,
        model.C,
        dt,
        n_samples,
        ordering=ordering,
        log_every=every,
        progress=progress if callable(log) else None,
        resume=resume,
        checkpoint=checkpoint,
        checkpoint_every=checkpoint_every,
    )
    sx = dict(model.sensor_x)
    _save(
        done,
        Y=res.Y,
        q_last=res.q_last,
        dt=float(dt),
        t_lu=res.t_lu,
        t_steps=res.t_steps,
        outputs=np.array(model.outputs),
        inputs=np.array(model.inputs),
        probe_x=model.probe_x,
        sensor_names=np.array(list(sx), dtype=str),
        sensor_x=np.array(list(sx.values()), float),
        case=model.case,
        profile=model.profile,
        fingerprint=fp,
        meta=json.dumps(meta),
    )
    spath.unlink(missing_ok=True)
    say(f"impulse run done: LU {res.t_lu:.1f} s, {res.t_steps:.1f} s of steps; {done}")
    return done


def _read_checked(path: Path, say: Callable[..., None], read: Callable[[Path], dict]):
    """``read(path)``, or None with the file set aside and a warning when it is unreadable
    (half-written, truncated, not an archive of this run)."""
    try:
        return read(path)
    except FlowError as exc:
        set_aside(path, str(exc), say)
        return None


def load_impulse(path: str | Path) -> dict:
    """``impulse.npz`` as a dict (names as lists of str, case/profile/fingerprint as str),
    every array checked (FlowError naming the file and the key otherwise)."""
    check = NpzCheck.read(path, FlowError, "impulse file")
    check.keys(("Y", "dt", "outputs", "inputs", "case", "profile", "fingerprint"))
    outs, ins = check.names("outputs"), check.names("inputs")
    r: dict[str, Any] = {
        "outputs": outs,
        "inputs": ins,
        "dt": check.scalar("dt", positive=True),
        "Y": check.real("Y", ndim=3),
    }
    if r["Y"].shape[:2] != (len(outs), len(ins)) or r["Y"].shape[2] < 2:
        raise check.fail(
            "Y", f"has shape {r['Y'].shape}, expected ({len(outs)}, {len(ins)}, >= 2 samples)"
        )
    for k in ("case", "profile", "fingerprint"):
        r[k] = check.text(k)
    names = check.names("sensor_names") if "sensor_names" in check else []
    r["sensor_names"] = names
    r["sensor_x"] = (
        check.real("sensor_x", shape=(len(names),)) if "sensor_x" in check else np.zeros(0)
    )
    r["probe_x"] = check.real("probe_x", ndim=1) if "probe_x" in check else np.zeros(0)
    for k in ("t_lu", "t_steps"):
        r[k] = check.scalar(k) if k in check else 0.0
    if "meta" in check:
        r["meta"] = check.text("meta")
    return r


def tail_ratio(Y: np.ndarray, fraction: float = 0.05) -> np.ndarray:
    """Per output and input: max |y| over the last ``fraction`` of the record over max |y|
    (a record long enough for the transforms has a small one)."""
    Y = np.asarray(Y)
    k = max(1, int(round(fraction * Y.shape[-1])))
    peak = np.abs(Y).max(axis=-1)
    return np.abs(Y[..., -k:]).max(axis=-1) / np.where(peak > 0, peak, 1.0)


def impulse_ident_data(
    imp: dict, setup: str = "feedback", source: dict[str, Any] | None = None
) -> IdentData:
    """DATA for ``mackopt ident`` from an impulse run: ``y`` = y_fb (feedback) or y_ff
    (feedforward), ``z`` = every output named ``z*`` in order, the bilinear sequences of
    :func:`~mackopt.flow.ns.timestep.bilinear_samples` (``sampling = "bilinear"``). ``source``
    (JSON-ready) is added to the run's own description (case, profile, n, dt, samples,
    fingerprint) and ends up in the ROM set's provenance."""
    if setup not in SETUP_SENSORS:
        raise FlowError(f"setup must be one of {list(SETUP_SENSORS)}, got {setup!r}")
    names = list(imp["outputs"])
    ys = SETUP_SENSORS[setup]
    if ys not in names:
        raise FlowError(f"the impulse run has no output {ys!r} (outputs {names[:10]}...)")
    for need in ("w", "u"):
        if need not in imp["inputs"]:
            raise FlowError(f"the impulse run has no input {need!r} (inputs {imp['inputs']})")
    iz = [i for i, s in enumerate(names) if s.startswith("z")]
    if not iz:
        raise FlowError("the impulse run has no performance sensor z*")
    iy = names.index(ys)
    iw, iu = imp["inputs"].index("w"), imp["inputs"].index("u")
    b = bilinear_samples(imp["Y"][[iy, *iz]])
    meta = json.loads(str(imp["meta"])) if "meta" in imp else {}
    src = {
        "tool": "mackopt flow impulse",
        "case": imp["case"],
        "profile": imp["profile"],
        "n": meta.get("n"),
        "dt": imp["dt"],
        "samples": int(imp["Y"].shape[-1]),
        "scheme": "crank-nicolson, bilinear sequence",
        "fingerprint": imp["fingerprint"],
        "tail_ratio_max": float(tail_ratio(imp["Y"][[iy, *iz]]).max()),
        **(source or {}),
    }
    return IdentData(
        dt=imp["dt"],
        y_w=b[0, iw],
        z_w=b[1:, iw],
        z_u=b[1:, iu],
        y_u=b[0, iu] if setup == "feedback" else None,
        sensors=[names[i] for i in iz],
        setup=setup,
        time_unit="delta0*/U_inf",
        sampling="bilinear",
        source=src,
    )


def frequency_responses(imp: dict, omegas: Any) -> np.ndarray:
    """``T(i omega)``, shape ``(n_omega, n_out, n_in)``, from the impulse run: the transform of
    the bilinear sequence at ``theta = (2/dt) atan(omega dt/2)`` (exact for a record that
    has decayed; see :func:`tail_ratio`). ``omega`` in ``U_inf/delta0*``, ``< pi/dt`` is
    not required (every omega maps below the Nyquist frequency) but accuracy needs
    ``omega dt`` well below 2."""
    om = np.atleast_1d(np.asarray(omegas, dtype=float))
    if not np.all(np.isfinite(om)) or np.any(om < 0):
        raise FlowError("frequencies must be finite and >= 0")
    dt = imp["dt"]
    b = bilinear_samples(imp["Y"])
    theta = (2.0 / dt) * np.arctan(0.5 * om * dt)
    E = np.exp(-1j * np.outer(theta * dt, np.arange(b.shape[-1])))
    return dt * np.einsum("wk,oik->woi", E, b)


def save_responses(imp: dict, omegas: Any, path: str | Path) -> Path:
    """``responses.npz`` (the format of ``mackopt flow responses``, read by ``flow
    evaluate`` and ``[full_model]``; :func:`mackopt.formats.responses.save_responses`) from the
    impulse run at ``omegas`` (sorted)."""

    om = np.sort(np.atleast_1d(np.asarray(omegas, dtype=float)))
    sx = dict(zip(imp["sensor_names"], np.asarray(imp["sensor_x"], float).tolist(), strict=True))
    return _save_frd(
        path,
        om,
        frequency_responses(imp, om),
        imp["outputs"],
        imp["inputs"],
        probe_x=np.asarray(imp["probe_x"], float),
        sensor_x=sx,
        case=imp["case"],
        profile=f"{imp['profile']} (CN impulse, dt = {imp['dt']:g})",
    )
