"""Results of ``mackopt run`` side by side (``mackopt compare A.json B.json ...``): reading
``result.json`` files, checking that they belong to one family (same set-up and full model),
the comparison table (markdown) and its bar chart.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mackopt._plot import save
from mackopt.errors import ReportError
from mackopt.jsonio import as_float, write_text_atomic
from mackopt.report.fmt import RESULT_FORMAT, loop_verdict, new_figure, scalars
from mackopt.report.fmt import fmt_num as _f

__all__ = [
    "load_result",
    "compare_results",
    "compare_table",
    "write_compare",
]


def load_result(path: str | Path) -> dict:
    """A ``result.json`` of ``mackopt run`` (format :data:`RESULT_FORMAT`)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ReportError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{p}: not a readable JSON file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != RESULT_FORMAT:
        raise ReportError(
            f"{p}: not a result of `mackopt run` (format {RESULT_FORMAT!r} expected; "
            "summary.json and start records are not result files)"
        )
    _check_result(doc, p)
    doc["_path"] = str(p)
    return doc


_NUMBER = (int, float)


def _field(doc: dict, key: str, types: tuple, p: Path, required: bool = False) -> Any:
    """The entry ``key`` (dotted path) of a result, checked to be of ``types`` (None allowed
    where not required); a missing optional entry (or parent) is None."""
    cur: Any = doc
    for part in key.split("."):
        if not isinstance(cur, dict) or part not in cur:
            if required:
                raise ReportError(f"{p}: key {key!r} is missing")
            return None
        cur = cur[part]
    if cur is None and not required:
        return None
    if not isinstance(cur, types) or (isinstance(cur, bool) and bool not in types):
        names = " or ".join(t.__name__ for t in types)
        raise ReportError(f"{p}: key {key!r} must be {names}, not {type(cur).__name__}")
    return cur


def _strings(doc: dict, key: str, p: Path, required: bool = False) -> list | None:
    v = _field(doc, key, (list,), p, required)
    if v is not None and not all(isinstance(s, str) for s in v):
        raise ReportError(f"{p}: key {key!r} must be a list of names")
    return v


def _check_result(doc: dict, p: Path) -> None:
    """Check the entries of a result that the comparison reads (types and lengths), so that
    a damaged file gives one error naming the key."""
    for key in ("problem", "setup", "structure.kind"):
        _field(doc, key, (str,), p, required=True)
    if isinstance(doc.get("family"), dict) and "time_unit" not in doc["family"]:
        raise ReportError(f"{p}: key 'family.time_unit' is missing")
    _field(doc, "family.time_unit", (str,), p)  # None: the plant states no time unit
    _field(doc, "structure.order", (int,), p, required=True)
    for names, pos in (("sensors", "positions"), ("set_sensors", "set_positions")):
        sensors = _strings(doc, f"family.{names}", p, required=names == "sensors")
        xs = _field(doc, f"family.{pos}", (list,), p)
        if xs is not None and (
            not all(isinstance(x, _NUMBER) and not isinstance(x, bool) for x in xs)
            or len(xs) != len(sensors or [])
        ):
            raise ReportError(f"{p}: key 'family.{pos}' must be one number per {names} entry")
    if "rom" not in doc:
        raise ReportError(f"{p}: key 'rom' is missing")
    for key in ("rom", "margins", "rom.h2_ratio", "lqg.rom", "lqg.margins", "lqg.rom.h2_ratio"):
        _field(doc, key, (dict,), p)
    evaluations = ("full_model.evaluation", "lqg.full")
    for key in ("full_model", *evaluations):
        _field(doc, key, (dict,), p)
    for ev in evaluations:
        for key in ("h2_ratio", "table2_used", "table2"):
            _field(doc, f"{ev}.{key}", (dict,), p)
        _field(doc, f"{ev}.stable", (bool,), p)
        _field(doc, f"{ev}.table2.reference", (str,), p)
    if _field(doc, "lqg", (dict,), p) is not None:
        _field(doc, "lqg.order", (int,), p, required=True)
    _field(doc, "robustness", (dict,), p)
    _field(doc, "robustness.off_design", (dict,), p)
    conds = _field(doc, "robustness.off_design.conditions", (list,), p)
    for i, c in enumerate(conds or []):
        key = f"robustness.off_design.conditions[{i}]"
        if not isinstance(c, dict) or not isinstance(c.get("name"), str):
            raise ReportError(f"{p}: key {key!r} must be a table with a 'name'")
        ctrls = c.get("controllers")
        if ctrls is not None and (
            not isinstance(ctrls, dict) or not all(isinstance(e, dict) for e in ctrls.values())
        ):
            raise ReportError(f"{p}: key '{key}.controllers' must hold one table per controller")


def _family_text(doc: dict) -> str:
    f = doc["family"]
    sets = f" of the set {f['set_sensors']}" if f.get("set_sensors") else ""
    return f"problem {doc['problem']!r}: sensors {f['sensors']}{sets}, time unit {f['time_unit']!r}"


def _same_family(a: dict, b: dict) -> bool:
    """Same flow and sensors: the same ROM-set sensors (names and positions when both know
    them; designs may use different subsets of them, as the paper's Table 2 does), or, for
    results without that record, the same problem sensors."""
    fa, fb = a["family"], b["family"]
    key = "set_sensors" if fa.get("set_sensors") and fb.get("set_sensors") else "sensors"
    pkey = "set_positions" if key == "set_sensors" else "positions"
    if fa[key] != fb[key] or fa["time_unit"] != fb["time_unit"]:
        return False
    if fa.get(pkey) and fb.get(pkey):
        pa, pb = np.asarray(fa[pkey], float), np.asarray(fb[pkey], float)
        return bool(np.allclose(pa, pb, rtol=1e-9, atol=1e-12))
    return True


def _compare_sensors(docs: list[dict]) -> list[str]:
    """The performance sensors of the results, in the ROM set's order."""
    used = {s for d in docs for s in d["family"]["sensors"]}
    order = docs[0]["family"].get("set_sensors") or docs[0]["family"]["sensors"]
    return [s for s in order if s in used] + sorted(used - set(order))


def compare_results(paths: Sequence[str | Path]) -> list[dict]:
    """Load result files and check that they can be put side by side: same performance
    sensors (names, and positions when both know them) and the same time unit, i.e. the
    same flow and sensors whatever the set-up (feedback, feedforward), structure or
    requirements. Raises :class:`ReportError` naming both files otherwise."""
    if len(paths) < 1:
        raise ReportError("compare needs at least one result file")
    docs = [load_result(p) for p in paths]
    ref = docs[0]
    for d in docs[1:]:
        if not _same_family(ref, d):
            raise ReportError(
                f"{d['_path']} ({_family_text(d)}) cannot be compared with {ref['_path']} "
                f"({_family_text(ref)}): compare needs results on the same performance sensors "
                "and time unit"
            )
    return docs


def _compare_rows(docs: list[dict]) -> list[dict]:
    rows = []
    for d in docs:
        label = Path(d["_path"]).parent.name or d["problem"]
        st = d["structure"]
        fm = d.get("full_model") or {}
        parts = [("structured", d, f"{st['kind']} {st['order']}", d.get("margins"))]
        if d.get("lqg"):
            q = d["lqg"]
            parts.append(("LQG", q, f"LQG {q['order']}", q.get("margins")))
        for kind, part, ctrl, m in parts:
            rom = part["rom"] or {}
            full = fm.get("evaluation") if kind == "structured" else part.get("full")
            rows.append(
                {
                    "result": label,
                    "problem": d["problem"],
                    "design": kind,
                    "setup": d["setup"],
                    "controller": ctrl,
                    "order": st["order"] if kind == "structured" else part["order"],
                    "objective": as_float(part.get("objective")),
                    "h2_ratio_rom": rom.get("h2_ratio") or {},
                    "h2_ratio_full": (full or {}).get("h2_ratio") or {},
                    "hinf_S": as_float(rom.get("hinf_S")),
                    "hinf_KS": as_float(rom.get("hinf_KS")),
                    "margins": scalars(m),
                    "full_model": (f"{fm.get('kind')}: {loop_verdict(full)}" if full else "-"),
                    "table2_used": ((full or {}).get("table2_used") or {}).get("closed"),
                    "table2_span": ((full or {}).get("table2") or {}).get("closed"),
                    "table2_reference": ((full or {}).get("table2") or {}).get("reference"),
                    "sensors": list(d["family"]["sensors"]),
                    "off_design": _off_design_cells(d, "K" if kind == "structured" else "LQG"),
                }
            )
    return rows


def _off_design_cells(doc: dict, label: str) -> dict[str, dict]:
    """Condition -> ``{table2, amplification, stable}`` of one controller of a result's
    ``robustness.off_design`` (empty without it)."""
    od = (doc.get("robustness") or {}).get("off_design") or {}
    out = {}
    for c in od.get("conditions", []):
        e = (c.get("controllers") or {}).get(label)
        if e is not None:
            out[c["name"]] = {k: e.get(k) for k in ("table2", "amplification", "stable")}
    return out


def compare_table(docs: list[dict]) -> str:
    """Markdown table of the results side by side (one row per controller)."""
    sensors = _compare_sensors(docs)
    rows = _compare_rows(docs)
    refs = sorted({r["table2_reference"] for r in rows} - {None})
    head = ["result", "design", "set-up", "controller", "objective"]
    head += [f"H2 ratio {s} (ROM / full)" for s in sensors]
    head += ["‖S‖∞", "‖KS‖∞", "GM [dB]", "PM [deg]", "modulus margin", "delay margin"]
    head += ["full model: loop"]
    if refs:
        head += [f"Table 2 (full, / H2₀({', '.join(refs)})): used z / span"]
    conds = list(dict.fromkeys(c for r in rows for c in r["off_design"]))
    head += [f"{c}: Table 2 / amplification" for c in conds]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        m = r["margins"]
        cells = [r["result"], r["design"], r["setup"], r["controller"], _f(r["objective"], 5)]
        cells += [
            f"{_f(r['h2_ratio_rom'].get(s))} / {_f(r['h2_ratio_full'].get(s))}"
            if s in r["sensors"]
            else "-"
            for s in sensors
        ]
        cells += [_f(r["hinf_S"]), _f(r["hinf_KS"])]
        cells += [
            _f(m.get(k))
            for k in ("gain_margin_db", "phase_margin", "modulus_margin", "delay_margin")
        ]
        cells += [r["full_model"]]
        if refs:
            cells += [f"{_f(r['table2_used'])} / {_f(r['table2_span'])}"]
        for c in conds:
            e = r["off_design"].get(c)
            cells.append(
                "-"
                if e is None
                else "UNSTABLE"
                if e["stable"] is False
                else f"{_f(e['table2'])} / {_f(e['amplification'])}"
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_compare(docs: list[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``compare.md`` (the table of :func:`compare_table`) and ``compare_h2.png``
    (H2 ratio per sensor and controller: full model where known, else ROM) into
    ``out_dir``; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sensors = _compare_sensors(docs)
    rows = _compare_rows(docs)
    fig, (ax,) = new_figure(size=(max(6.0, 1.2 * len(rows) * len(sensors) + 2), 4.5))
    idx = np.arange(len(sensors))
    width = 0.8 / max(len(rows), 1)
    for i, r in enumerate(rows):
        src = r["h2_ratio_full"] if r["h2_ratio_full"] else r["h2_ratio_rom"]
        tag = "full" if r["h2_ratio_full"] else "ROM"
        ax.bar(
            idx + i * width,
            [as_float(src.get(s)) for s in sensors],
            width,
            label=f"{r['result']} {r['design']} ({tag})",
        )
    ax.set_xticks(idx + 0.4 - width / 2, sensors)
    ax.axhline(1.0, color="0.5", lw=0.8)
    ax.set_ylabel("H2 ratio with / without control")
    ax.set_title("H2 reduction per performance sensor")
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    png = out / "compare_h2.png"
    save(fig, png, dpi=110)
    md = out / "compare.md"
    files = ", ".join(f"`{d['_path']}`" for d in docs)
    write_text_atomic(
        md,
        f"# Comparison\n\n![H2 ratios](compare_h2.png)\n\nResults: {files}.\n\n"
        + compare_table(docs)
        + "\nH2 ratio: H2 norm of T_zw with / without control (ROM; full model when the run "
        "evaluated one). Margins of L = -T_yu K (none in feedforward).\n",
    )
    return md, png
