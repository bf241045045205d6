"""Seeded mutations of every file kind mackopt reads: each ends in a valid load or in one
line of the reader's own error (a :class:`mackopt.errors.MackoptError`), never another
exception and never a load whose numbers differ from the file's (a complex value cast to
real, a NaN let through). Most cases run in-process on the loaders; a few through the real
command line (exit status 2, one stderr line, no traceback). Also: Ctrl-C in a command is
one line and exit status 130, and every file written goes through the atomic writers.

docs/reliability.md lists the classes of bad input and the tests that show them.
"""

from __future__ import annotations

import ast
import io
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mackopt import errors
from mackopt._npz import read_npz, write_npz_atomic
from mackopt._plot import save, subplots
from mackopt.cli import main
from mackopt.cli.common import USER_ERRORS
from mackopt.cli.flow import base_operator, read_base_flow
from mackopt.errors import FlowError, IdentError, MackoptError, PlantError, RomSetError
from mackopt.flow.ns.impulse import load_checkpoint, load_impulse
from mackopt.formats.controller import load_controller
from mackopt.formats.identdata import IdentData
from mackopt.formats.responses import load_responses, save_responses
from mackopt.formats.romset import RomSet
from mackopt.jsonio import atomic_open, write_json_atomic, write_text_atomic
from mackopt.synthesis.plant import LFTPlant

ROOT = Path(__file__).resolve().parents[1]
N_CASES = 120  # mutations per file kind

# ---------------------------------------------------------------------------- valid files


def _plant_arrays() -> dict[str, np.ndarray]:
    with np.load(ROOT / "problems" / "minimal_plant.npz") as d:
        return {k: np.array(d[k]) for k in d.files}


def _romset_arrays() -> dict[str, np.ndarray]:
    with np.load(ROOT / "models" / "gl_feedback.npz") as d:
        return {k: np.array(d[k]) for k in d.files}


def _data_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    n = 40
    t = np.arange(n) * 0.5
    return {
        "dt": np.float64(0.5),
        "y_w": np.exp(-t) * rng.standard_normal(n),
        "z_w": np.exp(-t)[None] * rng.standard_normal((2, n)),
        "z_u": np.exp(-t)[None] * rng.standard_normal((2, n)),
        "y_u": np.exp(-t) * rng.standard_normal(n),
        "sensors": np.array(["z1", "z2"]),
        "setup": np.array("feedback"),
        "time_unit": np.array("nondimensional"),
        "t_w": t,
        "t_u": t,
        "sampling": np.array("impulse"),
    }


OUTS, INS = ["y_ff", "y_fb", "z1", "probe0"], ["w", "u"]


def _responses_arrays(tmp: Path) -> dict[str, np.ndarray]:
    om = np.linspace(0.0, 2.0, 6)
    s = 1j * om[:, None, None]
    T = (1.0 + np.arange(8).reshape(1, 4, 2)) / (s + 1.0 + np.arange(2))
    path = save_responses(
        tmp / "valid_responses.npz",
        om,
        T,
        OUTS,
        INS,
        probe_x=[3.0],
        sensor_x={"y_ff": 0.0, "y_fb": 1.0, "z1": 2.0},
        case="test",
        profile="fuzz",
    )
    with np.load(path) as d:
        return {k: np.array(d[k]) for k in d.files}


def _controller_arrays() -> dict[str, np.ndarray]:
    return {
        "A": np.array([[-1.0, 0.5], [0.0, -2.0]]),
        "B": np.array([[1.0], [0.5]]),
        "C": np.array([[0.3, -0.2]]),
        "D": np.array([[0.0]]),
    }


def _npz_bytes(arrays: dict) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


# ---------------------------------------------------------------------------- mutations
NUMBER_CHANGES = ("nan", "inf", "complex", "text")  # a load that succeeds is wrong


def _numeric_keys(arrays: dict) -> list[str]:
    return [k for k, a in arrays.items() if np.asarray(a).dtype.kind in "biufc"]


def mutate(arrays: dict, rng: np.random.Generator) -> tuple[str, str | None, bytes]:
    """One seeded mutation of a valid file: (kind, key or None, the file's bytes)."""
    kinds = (
        "nan",
        "inf",
        "complex",
        "text",
        "object",
        "shape",
        "ndim",
        "missing",
        "unknown",
        "truncate",
        "random",
        "empty",
        "flip",
        "scalar",
    )
    kind = str(rng.choice(kinds))
    a = {k: np.array(v) for k, v in arrays.items()}
    numeric = [k for k in _numeric_keys(a) if a[k].size]
    key = str(rng.choice(numeric)) if numeric else None
    good = _npz_bytes(arrays)
    if kind in ("nan", "inf") and key is not None:
        v = a[key].astype(np.complex128 if a[key].dtype.kind == "c" else np.float64)
        idx = tuple(int(rng.integers(s)) for s in v.shape)
        v[idx] = np.nan if kind == "nan" else rng.choice([np.inf, -np.inf])
        a[key] = v
    elif kind == "complex":  # a real array made complex (an array that is complex already
        real = [k for k in numeric if a[k].dtype.kind != "c"]  # may change legitimately)
        key = str(rng.choice(real)) if real else None
        if key is not None:
            a[key] = a[key].astype(np.complex128) + 1j * (1.0 + rng.random(a[key].shape))
    elif kind == "text" and key is not None:
        a[key] = a[key].astype(str)
    elif kind == "object":
        key = str(rng.choice(list(a)))
        a[key] = np.array([None, 1.0], dtype=object)
    elif kind == "shape" and key is not None:
        v = a[key]
        if v.ndim >= 1 and v.shape[0] > 1:
            a[key] = v[:-1]
        else:
            a[key] = np.concatenate([np.atleast_1d(v), np.atleast_1d(v)])
    elif kind == "ndim" and key is not None:
        a[key] = a[key][..., None, None]
    elif kind == "missing":
        key = str(rng.choice(list(a)))
        del a[key]
    elif kind == "unknown":
        key = "stray_key"
        a[key] = np.zeros(2)
    elif kind == "truncate":
        return kind, None, good[: int(rng.integers(0, len(good)))]
    elif kind == "random":
        return kind, None, rng.bytes(int(rng.integers(1, 2000)))
    elif kind == "empty":
        return kind, None, b""
    elif kind == "flip":
        b = bytearray(good)
        for _ in range(int(rng.integers(1, 4))):
            b[int(rng.integers(len(b)))] ^= 1 << int(rng.integers(8))
        return kind, None, bytes(b)
    elif kind == "scalar" and key is not None:
        a[key] = np.float64(1.5)
    buf = io.BytesIO()
    np.savez(buf, **a)  # object arrays are pickled: the readers must refuse them
    return kind, key, buf.getvalue()


def _one_line_error(exc: BaseException, path: Path) -> None:
    msg = str(exc)
    assert "\n" not in msg, msg
    assert str(path) in msg or path.name in msg, msg


def _fuzz(tmp_path, arrays, load, error, same, seed, n=N_CASES) -> dict[str, int]:
    """``n`` mutations of ``arrays``, each loaded: returns the count of each outcome."""
    rng = np.random.default_rng(seed)
    outcomes: dict[str, int] = {}
    for i in range(n):
        kind, key, data = mutate(arrays, rng)
        path = tmp_path / f"case{i}.npz"
        path.write_bytes(data)
        try:
            loaded = load(path)
        except error as exc:
            _one_line_error(exc, path)
            outcomes["error"] = outcomes.get("error", 0) + 1
        else:
            assert kind not in NUMBER_CHANGES, (kind, key, "accepted")
            if kind == "flip":  # a damaged file that still loads holds the same numbers
                assert same(loaded), (kind, "loaded different numbers")
            outcomes["loaded"] = outcomes.get("loaded", 0) + 1
    return outcomes


def test_fuzz_lft_plants(tmp_path):
    arrays = _plant_arrays()
    ref = LFTPlant.from_npz(ROOT / "problems" / "minimal_plant.npz")

    def same(p):
        return all(
            np.array_equal(a, b)
            for a, b in zip(p.matrices().values(), ref.matrices().values(), strict=True)
        )

    out = _fuzz(tmp_path, arrays, LFTPlant.from_npz, PlantError, same, seed=1)
    assert out.get("error", 0) >= N_CASES // 2


def test_fuzz_romsets(tmp_path):
    arrays = _romset_arrays()
    ref = RomSet.load(ROOT / "models" / "gl_feedback.npz")
    out = _fuzz(tmp_path, arrays, RomSet.load, RomSetError, lambda r: r == ref, seed=2)
    assert out.get("error", 0) >= N_CASES // 2


def test_fuzz_data_files(tmp_path):
    arrays = _data_arrays()
    ref_path = tmp_path / "valid_data.npz"
    ref_path.write_bytes(_npz_bytes(arrays))
    ref = IdentData.load(ref_path)

    def same(d):
        return all(
            np.array_equal(getattr(d, k), getattr(ref, k)) for k in ("y_w", "z_w", "z_u", "y_u")
        )

    out = _fuzz(tmp_path, arrays, IdentData.load, IdentError, same, seed=3)
    assert out.get("error", 0) >= N_CASES // 2


def test_fuzz_frequency_responses(tmp_path):
    arrays = _responses_arrays(tmp_path)
    ref = load_responses(tmp_path / "valid_responses.npz")

    def same(r):
        return np.array_equal(r["T"], ref["T"]) and np.array_equal(r["omegas"], ref["omegas"])

    out = _fuzz(tmp_path, arrays, load_responses, FlowError, same, seed=4)
    assert out.get("error", 0) >= N_CASES // 2


def test_fuzz_controller_npz(tmp_path):
    arrays = _controller_arrays()
    ref, _ = load_controller(_write(tmp_path / "valid_k.npz", _npz_bytes(arrays)))

    def same(k):
        return all(np.array_equal(getattr(k[0], m), getattr(ref, m)) for m in "ABCD")

    out = _fuzz(tmp_path, arrays, load_controller, FlowError, same, seed=5)
    assert out.get("error", 0) >= N_CASES // 2


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _json_mutation(doc: dict, rng: np.random.Generator) -> tuple[str, bytes]:
    c = json.loads(json.dumps(doc))
    K = c["controller"]
    key = str(rng.choice(list("ABCD")))
    kind = str(
        rng.choice(
            ["nan", "inf", "text", "null", "bool", "complex", "ragged", "missing", "shape",
             "truncate", "random", "empty", "list"]
        )
    )  # fmt: skip
    text = json.dumps(c)
    if kind == "nan":
        K[key] = [[float("nan")] * len(np.atleast_2d(K[key])[0])] * len(np.atleast_2d(K[key]))
    elif kind == "inf":
        K[key] = "inf"
    elif kind == "text":
        K[key] = [["1.5"] * len(np.atleast_2d(K[key])[0])] * len(np.atleast_2d(K[key]))
    elif kind == "null":
        K[key] = None
    elif kind == "bool":
        K[key] = [[True] * len(np.atleast_2d(K[key])[0])] * len(np.atleast_2d(K[key]))
    elif kind == "complex":  # what jsonable writes for complex entries: [re, im] pairs
        K[key] = [[[v, 1.0] for v in row] for row in np.atleast_2d(K[key]).tolist()]
    elif kind == "ragged":
        K[key] = [[1.0, 2.0], [3.0]]
    elif kind == "missing":
        del K[key]
    elif kind == "shape":
        K[key] = np.ones((3, 3)).tolist()
    elif kind == "list":
        c = [c]
    if kind == "truncate":
        return kind, text.encode()[: int(rng.integers(len(text)))]
    if kind == "random":
        return kind, rng.bytes(int(rng.integers(1, 500)))
    if kind == "empty":
        return kind, b""
    return kind, json.dumps(c).encode()


def test_fuzz_controller_json(tmp_path):
    doc = {"controller": {k: v.tolist() for k, v in _controller_arrays().items()}}
    rng = np.random.default_rng(6)
    for i in range(N_CASES):
        kind, data = _json_mutation(doc, rng)
        path = _write(tmp_path / f"k{i}.json", data)
        try:
            load_controller(path)
        except FlowError as exc:
            _one_line_error(exc, path)
        else:
            assert kind not in ("nan", "inf", "text", "bool", "complex", "null"), kind


def test_fuzz_base_flows_and_impulse_files(tmp_path):
    """Base flows (``mackopt flow base``), impulse results and checkpoints: a damaged file
    is one FlowError naming it."""
    rng = np.random.default_rng(7)
    base = {
        "z": np.linspace(0.5, 1.5, 12),
        "Tw": np.full(4, 4.4),
        "Q": np.ones((4, 3, 4)),
        "profile": np.array("coarse"),
        "case": np.array("paper"),
    }
    imp = {
        "Y": rng.standard_normal((3, 2, 20)),
        "dt": np.float64(1.0),
        "outputs": np.array(["y_fb", "z1", "z2"]),
        "inputs": np.array(["w", "u"]),
        "case": np.array("paper"),
        "profile": np.array("coarse"),
        "fingerprint": np.array("abc"),
        "sensor_names": np.array(["z1"]),
        "sensor_x": np.array([1.0]),
        "probe_x": np.zeros(0),
    }
    state = {
        "k": np.int64(5),
        "q": rng.standard_normal((12, 2)),
        "Y": rng.standard_normal((3, 2, 20)),
        "meta": np.array(json.dumps({"fingerprint": "abc", "dt": 1.0})),
    }
    loaders = (
        (base, read_base_flow),
        (imp, load_impulse),
        (state, lambda p: load_checkpoint(p, 12, 3, 2)),
    )
    for arrays, load in loaders:
        load(_write(tmp_path / "valid.npz", _npz_bytes(arrays)))
        for i in range(40):
            kind, key, data = mutate(arrays, rng)
            path = _write(tmp_path / f"f{i}.npz", data)
            try:
                load(path)
            except FlowError as exc:
                _one_line_error(exc, path)
            else:
                assert kind not in NUMBER_CHANGES, (kind, key)
    # physical range: a negative wall temperature
    bad = dict(base, Tw=np.full(4, -1.0))
    with pytest.raises(FlowError, match=r"Tw must be > 0"):
        read_base_flow(_write(tmp_path / "cold.npz", _npz_bytes(bad)))


def test_base_flow_state_must_be_physical(tmp_path):
    """A base flow whose unknowns give a negative density or temperature is refused before
    any operator is linearized around it."""
    from mackopt.flow.ns.mesh import Mesh, mesh_profile
    from mackopt.flow.ns.operator import NSOperator

    op = NSOperator(Mesh.build(mesh_profile("coarse")))
    z = op.initial_guess()
    assert base_operator(tmp_path, "coarse", op.case, z, "deviation").n == z.size
    with pytest.raises(FlowError, match="not a physical state: (density|temperature)"):
        base_operator(tmp_path, "coarse", op.case, -z, "deviation")


def test_responses_with_nan_in_t_yu_is_refused_at_load(tmp_path):
    """NaN in the measurement-to-actuator block (T_yu) is refused by the reader, naming
    the key and the index (it would otherwise reach an SVD in the report)."""
    arrays = _responses_arrays(tmp_path)
    T = arrays["T"].copy()
    T[2, OUTS.index("y_fb"), INS.index("u")] = np.nan
    path = _write(tmp_path / "tyu.npz", _npz_bytes({**arrays, "T": T}))
    with pytest.raises(FlowError, match=r"responses file .*tyu\.npz: T has a non-finite value"):
        load_responses(path)


def test_inconsistent_grids_and_names_are_refused(tmp_path):
    arrays = _responses_arrays(tmp_path)
    cases = {
        "omegas must be strictly increasing": {"omegas": arrays["omegas"][::-1].copy()},
        "omegas must be >= 0": {"omegas": arrays["omegas"] - 1.0},
        r"outputs names \['z1'\] appear more than once": {
            "outputs": np.array(["y_ff", "y_fb", "z1", "z1"])
        },
        r"sensor_names names \['z1'\] appear more than once": {
            "sensor_names": np.array(["y_ff", "z1", "z1"])
        },
        r"sensor_x has shape \(2,\), expected \(3,\)": {"sensor_x": np.zeros(2)},
    }
    for match, change in cases.items():
        path = _write(tmp_path / "r.npz", _npz_bytes({**arrays, **change}))
        with pytest.raises(FlowError, match=match):
            load_responses(path)


# ---------------------------------------------------------------------------- the CLI


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "mackopt", *args, "-q"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _assert_user_error(r: subprocess.CompletedProcess, *words: str) -> None:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert len(lines) == 1 and lines[0].startswith("mackopt: error: "), r.stderr
    for w in words:
        assert w in lines[0], lines[0]


def test_cli_bad_files_are_one_line_and_status_2(tmp_path):
    rng = np.random.default_rng(8)
    # DATA of random bytes
    _write(tmp_path / "data.npz", rng.bytes(300))
    _assert_user_error(_cli("ident", "data.npz", cwd=tmp_path), "DATA file", "data.npz")
    # a controller with a complex matrix, on responses with NaN in T_yu
    arrays = _responses_arrays(tmp_path)
    T = arrays["T"].copy()
    T[1, 1, 1] = np.nan
    _write(tmp_path / "resp.npz", _npz_bytes({**arrays, "T": T}))
    k = _controller_arrays()
    _write(tmp_path / "k.npz", _npz_bytes(k))
    r = _cli("flow", "evaluate", "--controller", "k.npz", "--responses", "resp.npz", cwd=tmp_path)
    _assert_user_error(r, "resp.npz", "T has a non-finite value")
    _write(tmp_path / "k.npz", _npz_bytes({**k, "C": k["C"] * (1 + 1j)}))
    shutil.copy(tmp_path / "valid_responses.npz", tmp_path / "resp.npz")
    r = _cli("flow", "evaluate", "--controller", "k.npz", "--responses", "resp.npz", cwd=tmp_path)
    _assert_user_error(r, "k.npz", "C has dtype complex128")
    # a problem whose frequency data hold NaN in T_yu: refused when the file is read
    prob = tmp_path / "p"
    shutil.copytree(ROOT / "problems", prob, ignore=shutil.ignore_patterns("*.py"))
    models = tmp_path / "models"
    models.mkdir()
    for f in ("gl_feedback.npz", "gl_responses.npz"):
        shutil.copy(ROOT / "models" / f, models / f)
    with np.load(models / "gl_responses.npz") as d:
        r_arrays = {key: np.array(d[key]) for key in d.files}
    outs, ins = list(r_arrays["outputs"]), list(r_arrays["inputs"])
    r_arrays["T"][5, outs.index("y_fb"), ins.index("u")] = np.nan
    _write(models / "gl_responses.npz", _npz_bytes(r_arrays))
    r = _cli("run", "gl_feedback_frd.toml", "--starts", "1", "--jobs", "1", cwd=prob)
    _assert_user_error(r, "gl_responses.npz", "T has a non-finite value")
    assert not (prob / "results").exists()  # refused before any start ran
    # an LFT plant of zero bytes
    (tmp_path / "plant.npz").write_bytes(b"")
    toml = (ROOT / "problems" / "minimal.toml").read_text()
    toml = toml.replace("minimal_plant.npz", str(tmp_path / "plant.npz"))
    _write(tmp_path / "m.toml", toml.encode())
    _assert_user_error(_cli("synth", "m.toml", cwd=tmp_path), "plant.npz", "is empty")


def test_every_mackopt_error_is_a_user_error():
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, USER_ERRORS), name
    assert issubclass(errors.NyquistError, MackoptError)


@pytest.mark.parametrize(
    ("argv", "target", "resume"),
    [
        (["ident", "DATA.npz"], "mackopt.cli.ident.IdentData.load", False),
        (["flow", "responses", "--omegas", "0.1"], "mackopt.cli.flow._base_flow", True),
        (["flow", "evaluate", "--controller", "k.npz"], "mackopt.cli.flow.evaluate_file", False),
        (["synth", "p.toml"], "mackopt.cli.synth.load_problem_file", True),
        (
            ["lst", "--mach", "4.5", "--Te", "65", "--Pr", "0.72", "--R", "1000", "--omega", "0.2"],
            "mackopt.cli.lst.LSTSolver",
            False,
        ),
    ],
)
def test_ctrl_c_is_one_line_and_status_130(argv, target, resume, monkeypatch, capsys, tmp_path):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    if target.endswith("IdentData.load"):
        monkeypatch.setattr(IdentData, "load", interrupt)
    else:
        monkeypatch.setattr(target, interrupt)
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "-q"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mackopt: interrupted"), err
    assert ("rerun the same command to resume" in err[0]) == resume


# ---------------------------------------------------------------------------- atomic writes


def test_atomic_writers_leave_the_old_file_when_interrupted(tmp_path):
    path = tmp_path / "a.npz"
    write_npz_atomic(path, {"x": np.arange(3)})
    with pytest.raises(KeyboardInterrupt), atomic_open(path) as fh:
        fh.write(b"half")
        raise KeyboardInterrupt
    assert np.array_equal(read_npz(path, FlowError, "file")["x"], np.arange(3))
    assert [p.name for p in tmp_path.iterdir()] == ["a.npz"]  # no temporary file left
    write_text_atomic(tmp_path / "t.md", "text")
    write_json_atomic(tmp_path / "j.json", {"a": 1})
    fig, ax = subplots()
    ax.plot([0, 1])
    save(fig, tmp_path / "f.png", dpi=50)
    assert (tmp_path / "f.png").read_bytes()[:4] == b"\x89PNG"
    assert json.loads((tmp_path / "j.json").read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "f.png", "j.json", "t.md"]
    with zipfile.ZipFile(path) as z:
        assert z.testzip() is None


WRITERS = {"savez", "savez_compressed", "write_text", "write_bytes", "savefig", "dump"}
ALLOWED = {"jsonio.py", "_npz.py", "_plot.py"}


def test_every_write_goes_through_the_atomic_helpers():
    """No module writes a file directly (``np.savez``, ``Path.write_text``, ``savefig``,
    ``json.dump`` to a file, ``open(..., "w")``): the ground-floor atomic writers do."""
    bad = []
    for path in (ROOT / "mackopt").rglob("*.py"):
        if path.name in ALLOWED:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Call):
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name == "dump" and (
                ast.unparse(f).split(".")[0] != "json"
                or (node.args[1:2] and "stdout" in ast.unparse(node.args[1]))
            ):
                continue  # --json output on stdout; a pickler's dump into memory
            mode = [a for a in node.args[1:2] if isinstance(a, ast.Constant)]
            writes_open = name == "open" and mode and any(c in str(mode[0].value) for c in "wax")
            if name in WRITERS or writes_open:
                bad.append(f"{path.relative_to(ROOT)}:{node.lineno} {name}")
    assert bad == []


def _pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not yet reaped, counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _worker_pid(_=None) -> int:
    return os.getpid()


@pytest.mark.parametrize("sigterm", ["default", "ignored"])
def test_worker_pool_stop_ends_the_workers_at_once(sigterm):
    """After Ctrl-C a sweep's process pool is ended at once: pending tasks cancelled, the
    running workers killed, also where SIGTERM is ignored (inherited from a parent that
    ignores it, as under some job runners), and without waiting for the running tasks."""
    import signal
    import time

    from mackopt._env import WorkerPool

    if not Path("/proc/self/stat").exists():
        pytest.skip("needs /proc")
    old = signal.signal(signal.SIGTERM, signal.SIG_IGN if sigterm == "ignored" else signal.SIG_DFL)
    try:
        pool = WorkerPool(2)
        pids = set(pool.map(_worker_pid, range(8)))
        futs = [pool.submit(time.sleep, 30) for _ in range(5)]
        time.sleep(0.5)
        t0 = time.perf_counter()
        pool.stop()
        while any(map(_pid_alive, pids)) and time.perf_counter() - t0 < 10:
            time.sleep(0.05)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert pids and not any(map(_pid_alive, pids))
    assert time.perf_counter() - t0 < 10
    assert futs[-1].cancelled()  # (one or two were already handed to a worker)


def test_fuzz_start_record_controllers():
    """Seeded damages of a start record's controller (rows lost or added, strings, nested
    lists, missing keys, matrices written flat): controller_from_record raises BatchError
    for every one; it never returns a reshaped (altered) controller."""
    from mackopt.synthesis.multistart import controller_from_record

    rng = np.random.default_rng(3)
    base = {
        "A": rng.normal(size=(2, 2)),
        "B": rng.normal(size=(2, 3)),
        "C": rng.normal(size=(1, 2)),
    }
    base["D"] = rng.normal(size=(1, 3))
    K = controller_from_record({"controller": {k: v.tolist() for k, v in base.items()}})
    assert np.array_equal(K.B, base["B"]) and K.D.shape == (1, 3)
    static = controller_from_record({"controller": {"A": [], "B": [], "C": [[]], "D": [[1.0]]}})
    assert static.nstates == 0 and static.D[0, 0] == 1.0
    kinds = ("drop_row", "add_row", "string", "nest", "missing", "flat")
    for seed in range(120):
        r = np.random.default_rng(seed)
        c = {k: v.tolist() for k, v in base.items()}
        key, kind = "ABCD"[r.integers(4)], kinds[r.integers(len(kinds))]
        if kind == "drop_row":
            c[key] = c[key][:-1]
        elif kind == "add_row":
            c[key] = c[key] + [c[key][0]]
        elif kind == "string":
            c[key][0][0] = "x"
        elif kind == "nest":
            c[key] = [c[key]]
        elif kind == "missing":
            del c[key]
        else:
            c[key] = np.ravel(c[key]).tolist()
        with pytest.raises(errors.BatchError, match="start record"):
            controller_from_record({"controller": c})


@pytest.mark.parametrize("kind", ["sweep", "resolvent"])
def test_parallel_sweeps_refuse_up_front_what_does_not_fit(kind, tmp_path, monkeypatch):
    """A sweep whose workers' LUs together exceed the allowed memory is refused before any
    frequency is computed, with the estimate and the number of jobs that fits; that number
    of jobs runs."""
    import scipy.sparse as sp
    from _small_flow import OMEGAS, model, norm

    from mackopt.flow.ns.linsolve import lu_peak_bytes
    from mackopt.flow.ns.resolvent_sweep import run_resolvent_sweep
    from mackopt.flow.ns.sweep import run_sweep

    m = model()
    each = lu_peak_bytes(1j * OMEGAS[0] * sp.identity(m.A.shape[0], dtype=complex) - m.A)
    monkeypatch.setenv("MACKOPT_LU_MAX_GIB", repr(1.5 * each / 2.0**30))
    monkeypatch.delenv("MACKOPT_LU_OOC_DIR", raising=False)

    def go(jobs):
        if kind == "sweep":
            return run_sweep(m, OMEGAS, tmp_path / kind, jobs=jobs, log=False)
        return run_resolvent_sweep(m.A, norm(), OMEGAS, tmp_path / kind, jobs=jobs, log=False)

    with pytest.raises(errors.FlowError, match=r"3 worker\(s\) .* use --jobs 1 ") as exc:
        go(3)
    assert "MACKOPT_LU_MAX_GIB" in str(exc.value)
    assert not list((tmp_path / kind / "freq").glob("*.npz"))
    assert len(go(1)["computed"]) == len(OMEGAS)
