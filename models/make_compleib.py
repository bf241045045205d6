"""Write the COMPleib v1.1 plants shipped in models/compleib/ and their PROVENANCE.json.

    python models/make_compleib.py DIR/COMPleib.m [--commit HASH] [--date-read YYYY-MM-DD]
    python models/make_compleib.py DIR/COMPleib.m --no-references   # plants and poles only

Source: F. Leibfritz, "COMPleib: COnstrained Matrix-optimization Problem library", version
1.1 (COMPleib.m, "Date: 09.03.2005 (last change)"), from the public copy in the GitHub
repository xi1ngang/Hinf-structured-output-Feedback, folder COMPlib_r1_1/ (COMPleib.m and the
.mat files it loads, which must lie next to it). A bare mirror of that repository gives the
files with, for example,

    git --git-dir=REPO show HEAD:COMPlib_r1_1/COMPleib.m > DIR/COMPleib.m
    git --git-dir=REPO show HEAD:COMPlib_r1_1/ac10.mat > DIR/ac10.mat      # and so on

How a plant is built: each case ``if(strmatch('NAME',ex,'exact')) ... end`` of COMPleib.m is
run by the small MATLAB evaluator below (matrix literals with MATLAB's whitespace rules,
numbers with exponents, + - * / ^ and transposes, ranges and indexing, zeros/ones/eye/sqrt/
size/inv, ``[a,b]=size(X)``, ``load name`` of the .mat files with scipy.io.loadmat), followed
by the file's common tail, transcribed in ``_compleib_tail`` (when a case leaves B1 empty:
B1 = I, C1 = I, D12 = [0; I], D11 = 0, D21 = 0). COMPleib returns no D22: D22 = 0.

Per plant, PROVENANCE.json records the dimensions, the open-loop poles (spectral abscissa,
unstable poles, poles on the imaginary axis: |Re| < 1e-9 * spectral radius), PBH tests of
(A, B2) stabilizability and (C2, A) detectability on the unstable and axis modes (on a
balanced realization), and two full-order references:

- H-infinity: SLICOT SB10AD, the routine of python-control's hinfsyn, through slycot
  (``hinf_attempt``: SB10AD's gamma by bisection from an admissible start, its job-3 value as
  hinfsyn computes it, and the best of several SB10AD controllers, certified);
- H2: control.h2syn (SLICOT SB10HD).

Where SLICOT's assumptions fail (D12 not of full column rank, D21 not of full row rank) or
its result does not certify, the plant is regularized (outputs eps*x and eps*u, inputs eps*I
into the state and the measurement) for each eps of 1e-6, 1e-5, 1e-4, 1e-3, and the smallest
certified value is kept. Every controller is certified on the ORIGINAL plant: closed-loop
eigenvalues, then control.linfnorm checked against a frequency grid (H-infinity) or Lyapunov
solves with both Gramians (H2). SB10AD is not reliable on several of these plants (its
admissibility test is not monotone in gamma): the certified values are achieved closed-loop
norms, i.e. upper bounds on the full-order optima, and 'gamma_matches_certified' says where
SB10AD's gamma agrees with them. Each synthesis (plant and norm) runs in its own process,
stopped after 60 s; SB10AD job 3 after 10 s. The same inputs give the same files (BLAS on one
thread; .npz written with fixed zip timestamps), apart from what a time limit cuts.

Order-0 (static output feedback) literature values for AC15, HE4, DLR2 and HF2D11 (HIFOO
3.501, hinfstruct) are quoted with their source in ORDER0_SOURCE.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import io
import json
import multiprocessing as mp
import re
import sys
import time
import zipfile
from pathlib import Path

import control
import numpy as np
import scipy
import scipy.io
import scipy.linalg

from mackopt.lti import PBH_RTOL, pbh_sigmas

here = Path(__file__).resolve().parent

PLANTS = (
    *(f"AC{k}" for k in range(1, 19)),
    *(f"HE{k}" for k in range(1, 7)),
    *(f"REA{k}" for k in range(1, 5)),
    *(f"DIS{k}" for k in range(1, 5)),
    "TG1",
    "DLR2",
    "HF2D11",
)
SOURCE_REPO = "xi1ngang/Hinf-structured-output-Feedback"
SOURCE_PATH = "COMPlib_r1_1/COMPleib.m"
SOURCE_COMMIT = "76873b794055d828a2b042ff8efed98c4aa1f752"
COMPLEIB_CITATION = (
    "F. Leibfritz, COMPleib: COnstrained Matrix-optimization Problem library -- a collection "
    "of test examples for nonlinear semidefinite programs, control system design and related "
    "problems, Tech.-Report, Universitaet Trier, 2003 (library version 1.1, COMPleib.m dated "
    "09.03.2005)"
)
AXIS_RTOL = 1e-9  # |Re(lambda)| < AXIS_RTOL * spectral radius: a pole on the imaginary axis
#                  (on the balanced realization of open_loop)
EPS_LADDER = (1e-6, 1e-5, 1e-4, 1e-3)
DELTAS = (1e-6, 1e-4, 1e-2, 1e-1)  # job-4 controllers at gamma * (1 + delta)
SCAN_POINTS = 49  # job-4 controllers on a geometric scan of gamma (see hinf_attempt)
JOB3_TIMEOUT_S = 10.0  # SB10AD job 3 (control.hinfsyn's job) runs for minutes on AC13
GRID_RTOL = 1e-6  # a frequency-grid peak above linfnorm by more: linfnorm not trusted
GRAMIAN_RTOL = 1e-6  # H2 by both Gramians: a larger relative gap marks the value unreliable
TIMEOUT_S = 60.0
NAMES = ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22")

# Order-0 (static output feedback) H-infinity values from the literature, as quoted in the
# source repository's figure3_table1_code.m (lines 88-90) for Table 1 of Guo et al. (2023);
# its model_based_methods.m computes them with hinfstruct (K0 = 0, rng('default'),
# hinfstructOptions('RandomStart', 5)) and HIFOO 3.501 (hifoo('NAME'), default options).
ORDER0_SOURCE = {
    "paper": (
        "X. Guo, D. Keivan, G. Dullerud, P. Seiler, B. Hu, 'Complexity of Derivative-Free "
        "Policy Optimization for Structured H-infinity Control', NeurIPS 2023 (Advances in "
        "Neural Information Processing Systems 36), Table 1"
    ),
    "quoted_from": f"github.com/{SOURCE_REPO} figure3_table1_code.m lines 88-90",
    "quote": [
        "% Basline values:    AC15      HF2D11       DLR2        HE4",
        "% Hifoo_val      = [15.2919   7.7237e4     4.0066e3     22.8382];",
        "% Hinfstruct_val = [15.2      7.72e4       4.01e3       22.8];",
    ],
    "methods": {
        "hifoo": "HIFOO 3.501, hifoo('NAME') with its default options, order 0",
        "hinfstruct": (
            "MATLAB hinfstruct, static gain realp K0 = 0, rng('default'), "
            "hinfstructOptions('RandomStart', 5)"
        ),
    },
    "note": (
        "The values are not confirmed in the HIFOO papers (Arzelier et al. 2011; Gumussoy et al."
        " 2009): they are cited as HIFOO 3.501 / hinfstruct (MATLAB) results, as given by the "
        "source repository for the paper above."
    ),
}
ORDER0 = {
    "AC15": {"hifoo": 15.2919, "hinfstruct": 15.2},
    "HE4": {"hifoo": 22.8382, "hinfstruct": 22.8},
    "DLR2": {"hifoo": 4.0066e3, "hinfstruct": 4.01e3},
    "HF2D11": {"hifoo": 7.7237e4, "hinfstruct": 7.72e4},
}


# --------------------------------------------------------------------------------------------
# A small MATLAB evaluator: enough for the COMPleib cases
# --------------------------------------------------------------------------------------------


class MatlabError(Exception):
    pass


_TOKEN_RE = re.compile(
    r"""
     (?P<ws>[ \t]+)
    |(?P<cont>\.\.\.[^\n]*(\n|$))
    |(?P<comment>%[^\n]*)
    |(?P<nl>\n)
    |(?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
    |(?P<name>[A-Za-z_]\w*)
    |(?P<op>\.\*|\./|\.\^|\.'|==|~=|<=|>=|&&|\|\||[-+*/\\^()\[\],;:=<>&|~'])
    """,
    re.VERBOSE,
)
_VALUE_END = {"num", "name", "str"}


class Tok:
    __slots__ = ("kind", "text", "space")

    def __init__(self, kind: str, text: str, space: bool):
        self.kind, self.text, self.space = kind, text, space

    def __repr__(self) -> str:
        return f"Tok({self.kind},{self.text!r},{self.space})"

    def is_op(self, *ops: str) -> bool:
        return self.kind == "op" and self.text in ops


def tokenize(src: str) -> list[Tok]:
    toks: list[Tok] = []
    pos, space = 0, False
    while pos < len(src):
        if src[pos] == "'":
            prev = toks[-1] if toks else None
            ends_value = prev is not None and (
                prev.kind in _VALUE_END or prev.is_op(")", "]", "'", ".'")
            )
            if ends_value and not space:  # transpose
                toks.append(Tok("op", "'", space))
                pos, space = pos + 1, False
                continue
            end = pos + 1
            while True:  # a string literal ('' is a quote inside it)
                end = src.index("'", end)
                if src[end + 1 : end + 2] == "'":
                    end += 2
                    continue
                break
            toks.append(Tok("str", src[pos + 1 : end].replace("''", "'"), space))
            pos, space = end + 1, False
            continue
        m = _TOKEN_RE.match(src, pos)
        if m is None:
            raise MatlabError(f"cannot read {src[pos : pos + 20]!r}")
        kind = m.lastgroup
        pos = m.end()
        if kind in ("ws", "cont", "comment"):
            space = True
            continue
        toks.append(Tok(kind, m.group(), space))
        space = False
    return toks


_ALL = object()  # ':' alone as an index


def _mat(x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    elif a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2:
        raise MatlabError(f"only 2-D arrays, got {a.ndim} dimensions")
    return a


def _is_scalar(a: np.ndarray) -> bool:
    return a.shape == (1, 1)


def _elementwise(op, a: np.ndarray, b: np.ndarray, what: str) -> np.ndarray:
    if _is_scalar(a) or _is_scalar(b) or a.shape == b.shape:
        return _mat(op(a, b))
    raise MatlabError(f"{what}: shapes {a.shape} and {b.shape} differ")


def _mtimes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if _is_scalar(a) or _is_scalar(b):
        return _mat(a * b)
    if a.shape[1] != b.shape[0]:
        raise MatlabError(f"*: inner dimensions {a.shape} and {b.shape} differ")
    return a @ b


def _mrdivide(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if _is_scalar(b):
        return _mat(a / b)
    return _mat(np.linalg.solve(b.T, a.T).T)


def _mldivide(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if _is_scalar(a):
        return _mat(b / a)
    return _mat(np.linalg.solve(a, b))


def _mpower(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if _is_scalar(a) and _is_scalar(b):
        return _mat(a**b)
    if _is_scalar(b) and float(b[0, 0]).is_integer() and a.shape[0] == a.shape[1]:
        return _mat(np.linalg.matrix_power(a, int(b[0, 0])))
    raise MatlabError("^: only scalars and integer powers of square matrices")


def _dims(args: list[np.ndarray], fname: str) -> tuple[int, int]:
    if not args:
        return 1, 1
    if len(args) == 1:
        a = args[0]
        if _is_scalar(a):
            n = int(a[0, 0])
            return n, n
        if a.size == 2:
            return int(a.flat[0]), int(a.flat[1])
        raise MatlabError(f"{fname}: bad size argument of shape {a.shape}")
    if len(args) == 2 and all(_is_scalar(a) for a in args):
        return int(args[0][0, 0]), int(args[1][0, 0])
    raise MatlabError(f"{fname}: unsupported arguments")


def _fn_size(args):
    if len(args) == 1:
        return _mat([args[0].shape])
    if len(args) == 2:
        d = int(args[1][0, 0])
        return _mat(args[0].shape[d - 1] if d <= 2 else 1)
    raise MatlabError("size: 1 or 2 arguments")


def _fn_zeros(args):
    return np.zeros(_dims(args, "zeros"))


def _fn_ones(args):
    return np.ones(_dims(args, "ones"))


def _fn_eye(args):
    return np.eye(*_dims(args, "eye"))


def _one(args, f, name):
    if len(args) != 1:
        raise MatlabError(f"{name}: one argument")
    return _mat(f(args[0]))


FUNCTIONS = {
    "zeros": _fn_zeros,
    "ones": _fn_ones,
    "eye": _fn_eye,
    "size": _fn_size,
    "sqrt": lambda a: _one(a, np.sqrt, "sqrt"),
    "abs": lambda a: _one(a, np.abs, "abs"),
    "inv": lambda a: _one(a, np.linalg.inv, "inv"),
    "isempty": lambda a: _mat(float(a[0].size == 0)),
}


class Evaluator:
    """Runs a list of MATLAB statements on a workspace of 2-D float arrays."""

    def __init__(self, data_dir: Path, workspace: dict[str, np.ndarray] | None = None):
        self.data_dir = Path(data_dir)
        self.ws: dict[str, np.ndarray] = dict(workspace or {})
        self.declared: dict[str, int] = {}  # literal scalar assignments to nx, nu, ...
        self.loaded: list[dict] = []

    # -- statements -----------------------------------------------------------------------
    def run(self, src: str) -> None:
        self.toks = tokenize(src)
        self.i = 0
        self.matrix_depth = [False]
        self.end_stack: list[int] = []
        while not self._eof():
            if self._peek().kind == "nl" or self._peek().is_op(";", ","):
                self.i += 1
                continue
            self._statement()
            if not self._eof():
                t = self._peek()
                if not (t.kind == "nl" or t.is_op(";", ",")):
                    raise MatlabError(f"unexpected {t.text!r} after a statement")

    def _eof(self) -> bool:
        return self.i >= len(self.toks)

    def _peek(self, k: int = 0) -> Tok:
        j = self.i + k
        return self.toks[j] if j < len(self.toks) else Tok("eof", "", False)

    def _next(self) -> Tok:
        t = self._peek()
        self.i += 1
        return t

    def _expect(self, text: str) -> None:
        t = self._next()
        if not t.is_op(text):
            raise MatlabError(f"expected {text!r}, got {t.text!r}")

    def _statement(self) -> None:
        t, t1 = self._peek(), self._peek(1)
        if t.kind == "name" and t.text == "load" and t1.kind == "name" and t1.space:
            self.i += 1
            names = []
            while self._peek().kind == "name":
                names.append(self._next().text)
            self._load(names[0], names[1:])
            return
        if t.kind == "name" and t1.is_op("="):
            self.i += 2
            start = self.i
            value = self._expr()
            literal = self.i - start == 1 and self.toks[start].kind == "num"
            if literal and t.text in ("nx", "nu", "ny", "nw", "nz", "n"):
                self.declared.setdefault(t.text, int(value[0, 0]))
            self.ws[t.text] = value
            return
        if t.is_op("["):  # [a, b] = size(X)
            j, names = self.i + 1, []
            while j < len(self.toks) and not self.toks[j].is_op("]"):
                if self.toks[j].kind == "name":
                    names.append(self.toks[j].text)
                elif not self.toks[j].is_op(","):
                    break
                j += 1
            if j + 1 < len(self.toks) and self.toks[j].is_op("]") and self.toks[j + 1].is_op("="):
                self.i = j + 2
                f = self._next()
                if f.text != "size" or not self._peek().is_op("("):
                    raise MatlabError("only [a,b]=size(X) is supported as a multiple assignment")
                self.i += 1
                self.matrix_depth.append(False)
                arg = self._expr()
                self.matrix_depth.pop()
                self._expect(")")
                for name, dim in zip(names, arg.shape, strict=False):
                    self.ws[name] = _mat(dim)
                return
        raise MatlabError(f"unsupported statement starting with {t.text!r}")

    def _load(self, name: str, only: list[str]) -> None:
        path = self.data_dir / (name if name.endswith(".mat") else name + ".mat")
        if not path.exists():
            raise MatlabError(f"load {name}: {path} does not exist")
        data = scipy.io.loadmat(path, squeeze_me=False)
        info = {"file": path.name, "sha256": _sha256(path.read_bytes()), "variables": {}}
        for key in sorted(data):
            if key.startswith("__") or (only and key not in only):
                continue
            raw = np.asarray(data[key])
            if raw.dtype.kind not in "biuf":
                raise MatlabError(f"load {name}: variable {key} of type {raw.dtype} unsupported")
            info["variables"][key] = {"shape": list(raw.shape), "class": raw.dtype.name}
            self.ws[key] = _mat(raw.astype(float))
        self.loaded.append(info)

    # -- expressions ----------------------------------------------------------------------
    def _in_matrix(self) -> bool:
        return self.matrix_depth[-1]

    def _element_ends_here(self) -> bool:
        """Inside [...]: ' -1' after a value starts a new element (MATLAB's rule)."""
        t, t1 = self._peek(), self._peek(1)
        return self._in_matrix() and t.space and not t1.space

    def _expr(self) -> np.ndarray:
        a = self._term()
        while self._peek().is_op("+", "-") and not self._element_ends_here():
            op = self._next().text
            b = self._term()
            a = _elementwise(np.add if op == "+" else np.subtract, a, b, op)
        return a

    def _term(self) -> np.ndarray:
        a = self._unary()
        while self._peek().is_op("*", "/", "\\", ".*", "./"):
            op = self._next().text
            b = self._unary()
            if op == "*":
                a = _mtimes(a, b)
            elif op == "/":
                a = _mrdivide(a, b)
            elif op == "\\":
                a = _mldivide(a, b)
            elif op == ".*":
                a = _elementwise(np.multiply, a, b, op)
            else:
                a = _elementwise(np.divide, a, b, op)
        return a

    def _unary(self) -> np.ndarray:
        if self._peek().is_op("-"):
            self.i += 1
            return -self._unary()
        if self._peek().is_op("+"):
            self.i += 1
            return self._unary()
        return self._power()

    def _power(self) -> np.ndarray:
        a = self._postfix()
        while self._peek().is_op("^", ".^"):
            op = self._next().text
            if self._peek().is_op("-", "+"):
                sign = -1.0 if self._next().text == "-" else 1.0
                b = sign * self._postfix()
            else:
                b = self._postfix()
            a = _mpower(a, b) if op == "^" else _elementwise(np.power, a, b, op)
        return a

    def _postfix(self) -> np.ndarray:
        a = self._primary()
        while self._peek().is_op("'", ".'") and not self._peek().space:
            self.i += 1
            a = a.T.copy()
        return a

    def _primary(self) -> np.ndarray:
        t = self._next()
        if t.kind == "num":
            return _mat(float(t.text))
        if t.is_op("("):
            self.matrix_depth.append(False)
            a = self._expr()
            self.matrix_depth.pop()
            self._expect(")")
            return a
        if t.is_op("["):
            return self._matrix()
        if t.kind == "name":
            if t.text == "end" and self.end_stack:
                return _mat(self.end_stack[-1])
            call = self._peek().is_op("(") and not (self._in_matrix() and self._peek().space)
            if t.text in self.ws:
                a = self.ws[t.text]
                return self._index(a) if call else a
            if t.text in FUNCTIONS:
                args = self._args() if call else []
                return FUNCTIONS[t.text](args)
            if t.text == "pi":
                return _mat(np.pi)
            raise MatlabError(f"undefined name {t.text!r}")
        raise MatlabError(f"unexpected {t.text!r}")

    def _args(self) -> list[np.ndarray]:
        self._expect("(")
        self.matrix_depth.append(False)
        args = []
        if not self._peek().is_op(")"):
            while True:
                args.append(self._expr())
                if self._peek().is_op(","):
                    self.i += 1
                    continue
                break
        self.matrix_depth.pop()
        self._expect(")")
        return args

    def _index(self, a: np.ndarray) -> np.ndarray:
        self._expect("(")
        self.matrix_depth.append(False)
        subs = []
        k = 0
        while True:
            if self._peek().is_op(":") and (self._peek(1).is_op(",", ")")):
                self.i += 1
                subs.append(_ALL)
            else:
                self.end_stack.append(a.shape[k] if k < 2 else 1)
                subs.append(self._range())
                self.end_stack.pop()
            k += 1
            if self._peek().is_op(","):
                self.i += 1
                continue
            break
        self.matrix_depth.pop()
        self._expect(")")
        if len(subs) == 1:  # linear (column-major) indexing
            flat = a.flatten(order="F")
            idx = np.arange(flat.size) if subs[0] is _ALL else self._ints(subs[0], flat.size)
            out = flat[idx]
            return _mat(out.reshape(-1, 1) if subs[0] is _ALL or a.shape[1] == 1 else out)
        if len(subs) != 2:
            raise MatlabError("only 1 or 2 subscripts")
        rows = np.arange(a.shape[0]) if subs[0] is _ALL else self._ints(subs[0], a.shape[0])
        cols = np.arange(a.shape[1]) if subs[1] is _ALL else self._ints(subs[1], a.shape[1])
        return a[np.ix_(rows, cols)].copy()

    @staticmethod
    def _ints(v: np.ndarray, n: int) -> np.ndarray:
        flat = v.flatten(order="F")
        if not np.all(flat == np.round(flat)) or np.any(flat < 1) or np.any(flat > n):
            raise MatlabError(f"index {flat} out of 1..{n}")
        return flat.astype(int) - 1

    def _range(self) -> np.ndarray:
        a = self._expr()
        if not self._peek().is_op(":"):
            return a
        self.i += 1
        b = self._expr()
        step = 1.0
        if self._peek().is_op(":"):
            self.i += 1
            step, b = float(b[0, 0]), self._expr()
        lo, hi = float(a[0, 0]), float(b[0, 0])
        n = int(np.floor((hi - lo) / step + 1e-10)) + 1
        return _mat(lo + step * np.arange(max(n, 0)))

    def _matrix(self) -> np.ndarray:
        self.matrix_depth.append(True)
        rows: list[list[np.ndarray]] = [[]]
        while True:
            t = self._peek()
            if t.is_op("]"):
                self.i += 1
                break
            if t.kind == "eof":
                raise MatlabError("unterminated [")
            if t.is_op(";") or t.kind == "nl":
                self.i += 1
                rows.append([])
                continue
            if t.is_op(","):
                self.i += 1
                continue
            rows[-1].append(self._expr())
        self.matrix_depth.pop()
        blocks = []
        for row in rows:
            parts = [p for p in row if p.size]
            if not parts:
                continue
            if len({p.shape[0] for p in parts}) != 1:
                raise MatlabError(f"horizontal concatenation of {[p.shape for p in parts]}")
            blocks.append(np.hstack(parts))
        if not blocks:
            return np.zeros((0, 0))
        if len({b.shape[1] for b in blocks}) != 1:
            raise MatlabError(f"vertical concatenation of {[b.shape for b in blocks]}")
        return np.vstack(blocks)


# --------------------------------------------------------------------------------------------
# COMPleib.m: cases, the common tail, the plants
# --------------------------------------------------------------------------------------------


def find_case(lines: list[str], name: str) -> tuple[int, int, str]:
    """(first line, last line, comment block above) of ``if(strmatch('name',ex,'exact'))``."""
    head = re.compile(r"^\s*if\s*\(\s*strmatch\s*\(\s*'" + re.escape(name) + r"'\s*,")
    starts = [k for k, line in enumerate(lines) if head.match(line)]
    if len(starts) != 1:
        raise MatlabError(f"case {name}: found {len(starts)} times in COMPleib.m")
    k0 = starts[0]
    k1 = k0 + 1
    while not re.match(r"^\s*end\s*(%.*)?$", lines[k1]):
        if re.match(r"^\s*(if|for|while|switch)\b", lines[k1]):
            raise MatlabError(f"case {name}: control flow inside the case")
        k1 += 1
    j = k0 - 1
    comment = []
    while j >= 0 and lines[j].lstrip().startswith("%"):
        comment.append(lines[j].strip())
        j -= 1
    comment = [c for c in reversed(comment) if not re.fullmatch(r"%[-%]*", c)]
    return k0, k1, "\n".join(comment)


def _compleib_tail(ws: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The lines after the last case of COMPleib.m, transcribed:

    [nx,nx]=size(A); [nx,nu]=size(B); [ny,nx]=size(C);
    if(isempty(B1))
     B1=eye(nx); C1=eye(nx);
     [nx,nw]=size(B1); [nz,nx]=size(C1);
     D12=[zeros(nz-nu,nu);eye(nu)];
     D11=zeros(nz,nw); D21=zeros(ny,nw);
    else
     [nx,nw]=size(B1); [nz,nx]=size(C1);
    end
    """
    A, B, C = ws["A"], ws["B"], ws["C"]
    nx, nu, ny = A.shape[0], B.shape[1], C.shape[0]
    out = {"A": A, "B2": B, "C2": C}
    if ws["B1"].size == 0:
        nw = nz = nx
        out["B1"], out["C1"] = np.eye(nx), np.eye(nx)
        out["D12"] = np.vstack([np.zeros((nz - nu, nu)), np.eye(nu)])
        out["D11"], out["D21"] = np.zeros((nz, nw)), np.zeros((ny, nw))
    else:
        for k in ("B1", "C1", "D11", "D12", "D21"):
            out[k] = ws[k]
    out["D22"] = np.zeros((ny, nu))
    return out


def build_plant(lines: list[str], name: str, data_dir: Path) -> tuple[dict, dict]:
    k0, k1, comment = find_case(lines, name)
    body = "\n".join(lines[k0 + 1 : k1]) + "\n"
    empty = np.zeros((0, 0))
    ev = Evaluator(data_dir, {k: empty for k in ("A", "B1", "B", "C1", "C", "D11", "D12", "D21")})
    ev.run(body)
    mats = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in _compleib_tail(ev.ws).items()}
    info = {
        "source_lines": [k0 + 1, k1 + 1],
        "source_comment": comment,
        "declared_in_case": ev.declared,
        "loaded": ev.loaded,
    }
    if ev.loaded:
        d22 = ev.ws.get("D22")
        if d22 is not None and d22.size:
            info["mat_file_D22_max_abs"] = float(np.max(np.abs(d22)))
    return mats, info


def dimensions(m: dict) -> dict:
    nx, nw, nu = m["A"].shape[0], m["B1"].shape[1], m["B2"].shape[1]
    nz, ny = m["C1"].shape[0], m["C2"].shape[0]
    shapes = {
        "A": (nx, nx),
        "B1": (nx, nw),
        "B2": (nx, nu),
        "C1": (nz, nx),
        "C2": (ny, nx),
        "D11": (nz, nw),
        "D12": (nz, nu),
        "D21": (ny, nw),
        "D22": (ny, nu),
    }
    for k, s in shapes.items():
        if m[k].shape != s:
            raise MatlabError(f"{k} has shape {m[k].shape}, expected {s}")
        if not np.all(np.isfinite(m[k])):
            raise MatlabError(f"{k} is not finite")
    return {"nx": nx, "nw": nw, "nz": nz, "nu": nu, "ny": ny}


# --------------------------------------------------------------------------------------------
# Open-loop analysis
# --------------------------------------------------------------------------------------------


def open_loop(m: dict) -> dict:
    A, B2, C2 = m["A"], m["B2"], m["C2"]
    lam = np.linalg.eigvals(A)
    rho = float(np.max(np.abs(lam)))
    axis_tol = AXIS_RTOL * rho
    on_axis = np.abs(lam.real) < axis_tol
    unstable = (lam.real >= axis_tol) & ~on_axis
    suspect = on_axis | unstable
    # PBH on a balanced realization (mackopt.lti.pbh_sigmas): badly scaled plants (AC10:
    # ||A|| ~ 1.6e7) are not judged by their largest entries
    sig_c, ctrb_tol, sig_o, obsv_tol = pbh_sigmas(A, B2, C2, lam[suspect])
    order = np.lexsort((lam.imag, lam.real))

    def pairs(mask):
        return [[float(lam[k].real), float(lam[k].imag)] for k in order if mask[k]]

    return {
        "spectral_abscissa": float(np.max(lam.real)),
        "spectral_radius": rho,
        "n_unstable": int(np.sum(unstable)),
        "n_imag_axis": int(np.sum(on_axis)),
        "unstable_poles": pairs(unstable),
        "imag_axis_poles": pairs(on_axis),
        "stabilizable": bool(all(s > ctrb_tol for s in sig_c)),
        "detectable": bool(all(s > obsv_tol for s in sig_o)),
        "pbh_min_sigma_ctrb": min(sig_c) if sig_c else None,
        "pbh_min_sigma_obsv": min(sig_o) if sig_o else None,
        "pbh_tol_ctrb": ctrb_tol,
        "pbh_tol_obsv": obsv_tol,
    }


# --------------------------------------------------------------------------------------------
# Full-order references (hinfsyn, h2syn), certified on the original plant
# --------------------------------------------------------------------------------------------


def plant_ss(m: dict) -> control.StateSpace:
    return control.ss(
        m["A"],
        np.hstack([m["B1"], m["B2"]]),
        np.vstack([m["C1"], m["C2"]]),
        np.block([[m["D11"], m["D12"]], [m["D21"], m["D22"]]]),
    )


def regularized(m: dict, eps: float) -> dict:
    """Outputs eps*x and eps*u appended to z; inputs eps*I into the state and the measurement
    appended to w (D22 = 0 kept)."""
    nx, nw, nu = m["A"].shape[0], m["B1"].shape[1], m["B2"].shape[1]
    nz, ny = m["C1"].shape[0], m["C2"].shape[0]
    B1 = np.hstack([m["B1"], eps * np.eye(nx), np.zeros((nx, ny))])
    D21 = np.hstack([m["D21"], np.zeros((ny, nx)), eps * np.eye(ny)])
    C1 = np.vstack([m["C1"], eps * np.eye(nx), np.zeros((nu, nx))])
    D12 = np.vstack([m["D12"], np.zeros((nx, nu)), eps * np.eye(nu)])
    D11 = np.zeros((nz + nx + nu, nw + nx + ny))
    D11[:nz, :nw] = m["D11"]
    return {**m, "B1": B1, "C1": C1, "D11": D11, "D12": D12, "D21": D21}


def closed_loop(m: dict, K: control.StateSpace) -> tuple[np.ndarray, ...]:
    """Lower LFT with u = K y (positive feedback), D22 = 0."""
    if np.any(m["D22"]):
        raise ValueError("D22 != 0 not supported")
    AK, BK, CK, DK = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (K.A, K.B, K.C, K.D))
    A, B1, B2, C1, C2 = m["A"], m["B1"], m["B2"], m["C1"], m["C2"]
    D11, D12, D21 = m["D11"], m["D12"], m["D21"]
    nk = AK.shape[0] if K.nstates else 0
    if nk == 0:
        AK, BK, CK = np.zeros((0, 0)), np.zeros((0, C2.shape[0])), np.zeros((B2.shape[1], 0))
    Acl = np.block([[A + B2 @ DK @ C2, B2 @ CK], [BK @ C2, AK]])
    Bcl = np.vstack([B1 + B2 @ DK @ D21, BK @ D21])
    Ccl = np.hstack([C1 + D12 @ DK @ C2, D12 @ CK])
    Dcl = D11 + D12 @ DK @ D21
    return Acl, Bcl, Ccl, Dcl


def _gramian(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """P with A P + P A' + B B' = 0, solved on the balanced A (as mackopt.lti does)."""
    Ab, (d, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    Bb = B / d[:, None]
    Pb = scipy.linalg.solve_continuous_lyapunov(Ab, -Bb @ Bb.T)
    return d[:, None] * Pb * d[None, :]


def h2_norm(cl: tuple[np.ndarray, ...]) -> tuple[float, float]:
    """(H2 norm, relative gap between its controllability- and observability-Gramian values);
    inf with a nonzero feedthrough."""
    Acl, Bcl, Ccl, Dcl = cl
    if np.any(Dcl != 0):
        return float("inf"), 0.0
    v1 = float(np.trace(Ccl @ _gramian(Acl, Bcl) @ Ccl.T))
    v2 = float(np.trace(Bcl.T @ _gramian(Acl.T, Ccl.T) @ Bcl))
    h = float(np.sqrt(max(0.5 * (v1 + v2), 0.0)))
    return h, abs(v1 - v2) / max(abs(v1), abs(v2), 1e-300)


def hinf_norm(cl: tuple[np.ndarray, ...]) -> tuple[float, float]:
    """(control.linfnorm, relative excess of a 400-point frequency grid's peak over it: > 0
    means linfnorm missed a peak)."""
    A, B, C, D = cl
    Ab, (d, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    sys_cl = control.ss(Ab, B / d[:, None], C * d[None, :], D)  # the same norm, balanced
    g, _ = control.linfnorm(sys_cl, tol=1e-10)
    ev = np.abs(np.linalg.eigvals(cl[0]))
    lo, hi = max(ev.min(), 1e-8) * 1e-3, max(ev.max(), 1e-8) * 1e3
    w = np.concatenate([[0.0], np.geomspace(lo, hi, 400)])
    resp = sys_cl.horner(1j * w)  # (outputs, inputs, frequencies)
    peak = max(float(np.linalg.norm(resp[:, :, k], 2)) for k in range(w.size))
    return float(g), (peak - float(g)) / max(float(g), 1e-300)


def _certify(m: dict, K: control.StateSpace, kind: str) -> dict:
    """Closed loop of K with the plant m: eigenvalues, then the H-infinity or H2 norm."""
    cl = closed_loop(m, K)
    ev = np.linalg.eigvals(cl[0])
    out = {
        "closed_loop_spectral_abscissa": float(np.max(ev.real)),
        "closed_loop_stable": bool(np.max(ev.real) < 0),
    }
    if out["closed_loop_stable"]:
        if kind == "hinf":
            out["norm"], out["grid_excess"] = hinf_norm(cl)
        else:
            out["norm"], out["gramian_gap"] = h2_norm(cl)
    return out


def _rank_problems(mm: dict) -> list[str]:
    """SLICOT's rank assumptions (A3) on D12 and D21 that fail for the plant ``mm``."""
    out = []
    for key, full, what in (("D12", 1, "column"), ("D21", 0, "row")):
        D = mm[key]
        need = D.shape[full]
        sv = np.linalg.svd(D, compute_uv=False) if D.size else np.zeros(0)
        rank = int(np.sum(sv > 1e-12 * max(1.0, sv[0] if sv.size else 0.0)))
        if rank < need:
            out.append(f"{key} ({D.shape[0]}x{D.shape[1]}) has rank {rank}, not full {what} rank")
    return out


def _sb10ad(mm: dict, gamma: float, job: int):
    from slycot import sb10ad

    P = plant_ss(mm)
    ny, nu = mm["C2"].shape[0], mm["B2"].shape[1]
    out = sb10ad(P.nstates, P.ninputs, P.noutputs, nu, ny, gamma, P.A, P.B, P.C, P.D, job=job)
    return float(out[0]), control.ss(out[1], out[2], out[3], out[4]), np.ravel(out[9])


def _ok(c: dict) -> bool:
    """A stable closed loop whose linfnorm no frequency-grid point exceeds (1e-6, relative)."""
    return c["closed_loop_stable"] and c["grid_excess"] <= GRID_RTOL


def _limited_child(conn, fn, args):
    try:
        conn.send(("ok", fn(*args)))
    except Exception as exc:
        conn.send(("error", f"{type(exc).__name__}: {exc}".strip()[:200]))
    finally:
        conn.close()


def _call_limited(fn, args, timeout: float):
    """fn(*args) in a forked process: its value, or a string saying why there is none."""
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_limited_child, args=(child, fn, args), daemon=False)
    proc.start()
    child.close()
    out = f"stopped after {timeout:g} s"
    if parent.poll(timeout):
        try:
            tag, value = parent.recv()
            out = value if tag == "ok" else f"error: {value}"
        except EOFError:
            out = "ended without a result"
    if proc.is_alive():
        proc.terminate()
    proc.join()
    return out


def _compact(checks: list[dict]) -> dict:
    """The candidate controllers of hinf_attempt in short: [controller, gamma, certified
    norm or None (unstable or unreliable)] except the scan and descent, counted."""
    listed = [
        [c["controller"], c["at_gamma"], c["norm"] if _ok(c) else None]
        for c in checks
        if c["controller"] not in ("scan", "1.0001*certified")
    ]
    scan = [c for c in checks if c["controller"] == "scan"]
    return {
        "listed": listed,
        "scan_admitted": len(scan),
        "scan_reliable": sum(_ok(c) for c in scan),
        "descent_steps": sum(c["controller"] == "1.0001*certified" for c in checks),
    }


def _sb10ad_raw(mm: dict, gamma: float, job: int):
    """(gamma, AK, BK, CK, DK) as plain arrays (they cross a process boundary)."""
    gam, K, _ = _sb10ad(mm, gamma, job)
    return gam, *(np.array(x, dtype=float) for x in (K.A, K.B, K.C, K.D))


def hinf_attempt(m: dict, mm: dict) -> dict:
    """SB10AD on the synthesis plant ``mm``; controllers certified on the original ``m``.

    gamma0: the first of 1e-3, 1e-2, ..., 1e15 that SB10AD job 4 (the suboptimal controller at
    that gamma) admits. gamma: SB10AD job 1 (bisection, SB10AD's tolerance sqrt(eps)) from
    gamma0, the value control.hinfsyn computes (hinfsyn: job 3 from 1e100). Certified: the
    smallest closed-loop norm on ``m`` among the job-1 controller, the job-3 controller
    (control.hinfsyn's job, from gamma0, stopped after JOB3_TIMEOUT_S), job-4 controllers at
    gamma*(1 + delta), delta in DELTAS, at gamma0, on a geometric scan of SCAN_POINTS gammas
    from max(gamma, gamma0, certified) down to 1e-2 * certified, then at 1.0001 * (certified
    so far) while that lowers it (SB10AD's own admissibility test is not monotone in gamma on
    the badly conditioned and regularized plants: job 1 stops at gamma = 600 on REA1, where
    job-4 controllers certify 1.19 and less)."""
    rec: dict = {}
    gamma0 = None
    for k in range(-3, 16):
        try:
            _sb10ad(mm, 10.0**k, 4)
        except Exception:
            continue
        gamma0 = 10.0**k
        break
    if gamma0 is None:
        rec["error"] = "SB10AD (job 4) admits no gamma in 1e-3 ... 1e15"
        return rec
    rec["gamma0"] = gamma0
    candidates = []
    try:
        gam, K, rcond = _sb10ad(mm, gamma0, 1)
        rec["gamma"], rec["rcond"] = gam, [float(x) for x in rcond]
        candidates.append(("gamma", gam, K))
    except Exception as exc:
        rec["job1_error"] = f"{type(exc).__name__}: {exc}".strip()[:200]
        gam = gamma0
    tried = set()
    for label, g in [*((f"gamma*(1+{d:g})", gam * (1 + d)) for d in DELTAS), ("gamma0", gamma0)]:
        if g in tried:
            continue
        tried.add(g)
        try:
            candidates.append((label, g, _sb10ad(mm, g, 4)[1]))
        except Exception:
            continue
    job3 = _call_limited(_sb10ad_raw, (mm, gamma0, 3), JOB3_TIMEOUT_S)
    if isinstance(job3, tuple):
        rec["gamma_job3"] = job3[0]
        candidates.append(("job3", job3[0], control.ss(*job3[1:])))
    else:
        rec["job3"] = job3
    best = None
    checks = []
    for label, g, K in candidates:
        c = _certify(m, K, "hinf")
        checks.append({"controller": label, "at_gamma": g, **c})
        if _ok(c) and (best is None or c["norm"] < best[1]["norm"]):
            best = (K, c, label, g)
    if best is not None:  # scan: SB10AD's admissibility is not monotone on these plants
        hi = max(gam, gamma0, best[1]["norm"])
        for g in np.geomspace(hi, 1e-2 * best[1]["norm"], SCAN_POINTS):
            try:
                K = _sb10ad(mm, float(g), 4)[1]
            except Exception:
                continue
            c = _certify(m, K, "hinf")
            checks.append({"controller": "scan", "at_gamma": float(g), **c})
            if _ok(c) and c["norm"] < best[1]["norm"]:
                best = (K, c, "scan", float(g))
    for _ in range(20):  # descend while SB10AD admits 1.0001 * the certified norm
        if best is None:
            break
        g = 1.0001 * best[1]["norm"]
        try:
            K = _sb10ad(mm, g, 4)[1]
        except Exception:
            break
        c = _certify(m, K, "hinf")
        checks.append({"controller": "1.0001*certified", "at_gamma": g, **c})
        if not (_ok(c) and c["norm"] < best[1]["norm"] * (1 - 1e-6)):
            break
        best = (K, c, "1.0001*certified", g)
    rec["controllers_checked"] = _compact(checks)
    if best is None:
        rec["closed_loop_stable"] = any(c["closed_loop_stable"] for c in checks)
        rec["error"] = "no controller with a stable closed loop and a reliable norm"
        return rec
    rec.update(
        closed_loop_stable=True,
        certified=best[1]["norm"],
        grid_excess=best[1]["grid_excess"],
        certified_controller=best[2],
        certified_at_gamma=best[3],
        controller_order=int(best[0].nstates),
    )
    return rec


def h2_attempt(m: dict, mm: dict) -> dict:
    """control.h2syn (SB10HD, which assumes D11 = 0) on ``mm`` with D11 = 0, certified on
    ``m``."""
    ny, nu = m["C2"].shape[0], m["B2"].shape[1]
    syn = {**mm, "D11": np.zeros_like(mm["D11"])}
    rec: dict = {}
    try:
        K = control.h2syn(plant_ss(syn), ny, nu)
    except Exception as exc:
        rec["error"] = f"{type(exc).__name__}: {exc}".strip()[:200]
        return rec
    c = _certify(m, K, "h2")
    rec["closed_loop_spectral_abscissa"] = c["closed_loop_spectral_abscissa"]
    rec["closed_loop_stable"] = c["closed_loop_stable"]
    rec["controller_order"] = int(K.nstates)
    if not c["closed_loop_stable"]:
        return rec
    rec["h2_synthesis_plant"], rec["gramian_gap_synthesis_plant"] = h2_norm(closed_loop(syn, K))
    rec["gramian_gap"] = c["gramian_gap"]
    if np.isfinite(c["norm"]):
        rec["certified"] = c["norm"]
    else:
        rec["certified"] = None
        rec["certified_infinite"] = True
        rec["h2_strictly_proper_part"], _ = h2_norm(
            closed_loop({**m, "D11": np.zeros_like(m["D11"])}, K)
        )
    return rec


def _reliable(rec: dict, kind: str) -> bool:
    if not rec.get("closed_loop_stable"):
        return False
    if kind == "hinf":
        return "certified" in rec and rec["grid_excess"] <= GRID_RTOL
    gaps = [rec["gramian_gap"], rec["gramian_gap_synthesis_plant"]]
    return all(g <= GRAMIAN_RTOL for g in gaps)


def _synth(m: dict, kind: str, report=None) -> dict:
    """The direct synthesis where SLICOT's rank assumptions hold and it certifies; else every
    eps of EPS_LADDER, the smallest reliable certified value kept."""
    attempts = []
    for eps in (0.0, *EPS_LADDER):
        mm = m if eps == 0.0 else regularized(m, eps)
        problems = _rank_problems({**mm, "D11": mm["D11"]})
        if problems:
            rec = {"eps": eps, "skipped": "; ".join(problems)}
        else:
            rec = {"eps": eps, **(hinf_attempt(m, mm) if kind == "hinf" else h2_attempt(m, mm))}
            rec["reliable"] = _reliable(rec, kind)
        attempts.append(rec)
        if report:
            report(rec)
        if eps == 0.0 and rec.get("reliable"):
            break
    return summarize(attempts, kind)


def summarize(attempts: list[dict], kind: str) -> dict:
    good = [a for a in attempts if a.get("reliable")]

    def key(a):
        v = a.get("certified")
        return (v is None, v if v is not None else 0.0, a["eps"])

    result: dict = {"status": "failed", "method": None, "eps": None}
    if good:
        best = min(good, key=key)
        result.update(
            status="infinite_norm" if best.get("certified_infinite") else "solved",
            method="direct" if best["eps"] == 0.0 else "regularized",
            eps=best["eps"],
            certified=best.get("certified"),
        )
        if kind == "hinf":
            result["gamma"] = best.get("gamma")
            if "gamma_job3" in best:
                result["gamma_job3"] = best["gamma_job3"]
            result["certified_controller"] = best["certified_controller"]
            g = best.get("gamma")
            ratio = best["certified"] / g if g else None
            result["certified_over_gamma"] = ratio
            result["gamma_matches_certified"] = bool(ratio is not None and abs(ratio - 1) <= 0.01)
        else:
            result["h2_synthesis_plant"] = best["h2_synthesis_plant"]
            if "h2_strictly_proper_part" in best:
                result["h2_strictly_proper_part"] = best["h2_strictly_proper_part"]
    result["attempts"] = attempts
    return result


def _worker(conn, m: dict, kind: str) -> None:
    try:
        from threadpoolctl import threadpool_limits

        with threadpool_limits(1):
            conn.send(("done", _synth(m, kind, report=lambda rec: conn.send(("attempt", rec)))))
    except Exception as exc:
        conn.send(("done", {"status": "failed", "error": f"{type(exc).__name__}: {exc}"[:300]}))
    finally:
        conn.close()


def reference(m: dict, kind: str, timeout: float = TIMEOUT_S) -> dict:
    """``_synth`` in a child process, stopped after ``timeout`` seconds."""
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_worker, args=(child, m, kind), daemon=False)
    proc.start()
    child.close()
    t_end = time.monotonic() + timeout
    attempts, out = [], None
    while out is None:
        left = t_end - time.monotonic()
        if left <= 0 or not parent.poll(left):
            out = summarize(attempts, kind)
            out["timeout_s"] = timeout
            if out["status"] == "failed":
                out["status"] = "timeout"
            out["timed_out"] = True
            break
        try:
            tag, payload = parent.recv()
        except EOFError:
            out = {
                "status": "failed",
                "error": "worker ended without a result",
                "attempts": attempts,
            }
            break
        if tag == "attempt":
            attempts.append(payload)
        else:
            out = payload
    if proc.is_alive():
        proc.terminate()
    proc.join()
    return out


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def _sha256(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> str:
    """An .npz as np.savez writes it, with fixed zip timestamps (byte-identical reruns)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for key in NAMES:
            item = io.BytesIO()
            np.lib.format.write_array(item, np.ascontiguousarray(arrays[key], dtype=np.float64))
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, item.getvalue())
    data = buf.getvalue()
    path.write_bytes(data)
    return _sha256(data)


def header_lines(lines: list[str]) -> dict:
    head = lines[:60]

    def grab(pat):
        return next((x.strip() for x in head if re.search(pat, x)), None)

    refs = []
    k = next(i for i, x in enumerate(head) if "References:" in x)
    for x in head[k + 1 :]:
        if x.strip().startswith("%  Input"):
            break
        if x.strip("% \t"):
            refs.append(x.strip())
    return {
        "first_line": lines[0].strip(),
        "version_line": grab(r"Version:"),
        "date_line": grab(r"Date:"),
        "author_line": grab(r"Author:"),
        "references": refs,
        "license": (
            "COMPleib.m states no license in its header; the source repository has no top-level "
            "license file (GPL v3 files there belong to HIFOO 3.501 and HANSO 2.0, not COMPleib)"
        ),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("compleib_m", type=Path, help="path of COMPleib.m (the .mat files beside it)")
    ap.add_argument("--out", type=Path, default=here / "compleib")
    ap.add_argument("--repo", default=SOURCE_REPO)
    ap.add_argument("--commit", default=SOURCE_COMMIT)
    ap.add_argument("--file-path", default=SOURCE_PATH)
    ap.add_argument("--date-read", default=_dt.date.today().isoformat())
    ap.add_argument("--timeout", type=float, default=TIMEOUT_S)
    ap.add_argument("--no-references", action="store_true")
    ap.add_argument("--only", nargs="+", metavar="NAME", help="a subset of the plants")
    args = ap.parse_args(argv)

    raw = args.compleib_m.read_bytes()
    lines = raw.decode("latin-1").replace("\r\n", "\n").replace("\r", "\n").split("\n")
    data_dir = args.compleib_m.parent
    args.out.mkdir(parents=True, exist_ok=True)
    prov_path = args.out / "PROVENANCE.json"
    old = json.loads(prov_path.read_text()) if prov_path.exists() else {}

    import slycot

    prov = {
        "description": (
            "COMPleib v1.1 plants for mackopt (LFTPlant.from_npz): x' = A x + B1 w + B2 u, "
            "z = C1 x + D11 w + D12 u, y = C2 x + D21 w + D22 u (COMPleib's B, C are B2, C2; "
            "COMPleib has no D22: D22 = 0); controller u = K y"
        ),
        "source": {
            "repository": args.repo,
            "url": f"https://github.com/{args.repo}",
            "commit": args.commit,
            "file": args.file_path,
            "sha256": _sha256(raw),
            "date_read": args.date_read,
            **header_lines(lines),
        },
        "compleib": {"version": "1.1", "citation": COMPLEIB_CITATION},
        "generator": {
            "script": "models/make_compleib.py",
            "versions": {
                "python": sys.version.split()[0],
                "numpy": np.__version__,
                "scipy": scipy.__version__,
                "python-control": control.__version__,
                "slycot": slycot.__version__,
            },
            "axis_rtol": AXIS_RTOL,
            "pbh_rtol": PBH_RTOL,
            "regularization": {
                "eps_ladder": list(EPS_LADDER),
                "rule": (
                    "z_aug = [z; eps x; eps u], w_aug = [w; w_x; w_y] with B1_aug = [B1, eps I, "
                    "0], D21_aug = [D21, 0, eps I], C1_aug = [C1; eps I; 0], D12_aug = [D12; 0; "
                    "eps I], D11 padded with zeros; tried only where the direct synthesis fails"
                ),
            },
            "hinfsyn": (
                "SLICOT SB10AD (python-control's hinfsyn routine) called through slycot: gamma0 ="
                " the first of 1e-3 ... 1e15 that job 4 (suboptimal controller) admits; 'gamma' ="
                " job 1 (bisection) from gamma0 and 'gamma_job3' = job 3 (bisection then "
                "scanning, control.hinfsyn's job) from gamma0, stopped after 10 s: on well-posed "
                "plants both equal control.hinfsyn's value (job 3 from 1e100; "
                "tests/test_compleib_data.py compares them). 'certified' = the smallest "
                "control.linfnorm(tol=1e-10) of the closed loop with the ORIGINAL plant "
                "(balanced), after its eigenvalues, among the job-1 and job-3 controllers and "
                "job-4 controllers at gamma*(1+delta), at gamma0, on a 49-point geometric scan of"
                " gamma down to 1e-2*certified and at 1.0001*(certified so far); a candidate "
                "counts only when a 400-point frequency grid does not exceed its linfnorm by more"
                " than 1e-6 (relative). The direct synthesis is skipped where D12 lacks full "
                "column rank or D21 full row rank; without a reliable direct result every eps is "
                "tried and the smallest certified value is the reference. "
                "'gamma_matches_certified' is false where certified and gamma differ by more than"
                " 1 %: SB10AD is unreliable there and the certified value is an upper bound on "
                "the full-order optimum, no more"
            ),
            "h2syn": (
                "control.h2syn (SLICOT SB10HD, which assumes D11 = 0: the synthesis plant has "
                "D11 = 0), the same eps rule; 'certified' = H2 norm of the closed loop with the "
                "ORIGINAL plant by Lyapunov solves on the balanced closed loop (controllability "
                "and observability Gramians; 'reliable' when they agree to 1e-6), null with "
                "certified_infinite where the closed-loop feedthrough D11 + D12 DK D21 is "
                "nonzero (then 'h2_strictly_proper_part' is the norm with D11 left out)"
            ),
            "timeout_s_per_synthesis": args.timeout,
        },
        "order0_references": {"source": ORDER0_SOURCE, "values": ORDER0},
        "plants": {},
        "skipped": {},
    }
    for name in args.only or PLANTS:
        try:
            mats, info = build_plant(lines, name, data_dir)
            dims = dimensions(mats)
        except (MatlabError, OSError, ValueError) as exc:
            prov["skipped"][name] = f"{type(exc).__name__}: {exc}"
            print(f"{name}: skipped ({exc})")
            continue
        entry = {"file": f"{name}.npz", **dims}
        decl = info.pop("declared_in_case")
        entry["declared_in_case"] = decl
        key = {"n": "nx"}
        mismatch = {
            k: [v, dims[key.get(k, k)]] for k, v in decl.items() if dims[key.get(k, k)] != v
        }
        if mismatch:
            entry["declared_mismatch"] = {
                k: f"case declares {k}={v[0]}, matrices give {v[1]}" for k, v in mismatch.items()
            }
        entry.update(info)
        entry["sha256"] = write_npz(args.out / f"{name}.npz", mats)
        entry["open_loop"] = open_loop(mats)
        if args.no_references:
            old_entry = old.get("plants", {}).get(name, {})
            for k in ("hinfsyn", "h2syn"):
                if k in old_entry:
                    entry[k] = old_entry[k]
        else:
            entry["hinfsyn"] = reference(mats, "hinf", args.timeout)
            entry["h2syn"] = reference(mats, "h2", args.timeout)
        if name in ORDER0:
            entry["order0_literature"] = ORDER0[name]
        prov["plants"][name] = entry
        ol = entry["open_loop"]
        hi, h2 = entry.get("hinfsyn", {}), entry.get("h2syn", {})
        print(
            f"{name}: nx={dims['nx']} nw={dims['nw']} nz={dims['nz']} nu={dims['nu']} "
            f"ny={dims['ny']} unstable={ol['n_unstable']} axis={ol['n_imag_axis']} "
            f"hinf={hi.get('certified', hi.get('status'))} ({hi.get('method')}, "
            f"eps={hi.get('eps')}) h2={h2.get('certified', h2.get('status'))} "
            f"({h2.get('method')}, eps={h2.get('eps')})",
            flush=True,
        )
    prov_path.write_text(json.dumps(prov, indent=1, allow_nan=False) + "\n")
    print(f"wrote {len(prov['plants'])} plants and {prov_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
