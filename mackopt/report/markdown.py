"""The markdown of ``report.md``: the Table 2 rows, the frequency-data and noisy-sensor
sections, the controller matrices, the whole report text; from the result document
(``result.json``) and its parts, nothing computed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mackopt.analysis.margins import comparison_table
from mackopt.analysis.offdesign import off_design_md
from mackopt.jsonio import as_float
from mackopt.report.fmt import fmt_num as _f
from mackopt.report.fmt import loop_verdict, scalars
from mackopt.synthesis.verify import jsonable


def _table2_row(label: str, doc_part: dict, sensors: list[str], setup: str) -> dict:
    rom = doc_part.get("rom") or {}
    full = doc_part.get("full") or {}
    m = doc_part.get("margins") or {}
    return {
        "design": label,
        "setup": setup,
        "controller": doc_part.get("controller_label"),
        "objective": doc_part.get("objective"),
        "h2_ratio_rom": {s: (rom.get("h2_ratio") or {}).get(s) for s in sensors},
        "h2_ratio_full": {s: (full.get("h2_ratio") or {}).get(s) for s in sensors}
        if full
        else None,
        "hinf_S": rom.get("hinf_S"),
        "hinf_KS": rom.get("hinf_KS"),
        "hinf_S_full": full.get("hinf_S") if full else None,
        "hinf_KS_full": full.get("hinf_KS") if full else None,
        "modulus_margin": m.get("modulus_margin"),
        "gain_margin_db": m.get("gain_margin_db"),
        "phase_margin": m.get("phase_margin"),
        "delay_margin": m.get("delay_margin"),
        "table2_rom": (doc_part.get("table2_rom") or {}).get("closed"),
        "table2_full": (full.get("table2") or {}).get("closed") if full else None,
        "table2_full_reference": (full.get("table2") or {}).get("reference") if full else None,
        "table2_full_used": (full.get("table2_used") or {}).get("closed") if full else None,
        "loop_full": loop_verdict(full) if full else None,
    }


def _table2_md(rows: list[dict], sensors: list[str]) -> str:
    has_full = any(r.get("h2_ratio_full") for r in rows)

    def pair(a: Any, b: Any) -> str:
        return f"{_f(a)} / {_f(b)}" if has_full else _f(a)

    tag = " (ROM / full)" if has_full else " (ROM)"
    head = ["design", "set-up", "controller", "objective"]
    head += [f"H2 ratio {s}{tag}" for s in sensors]
    ref = sensors[0] if sensors else "z1"
    head += [f"max_x H2(x)/H2₀({ref}){tag}"]
    head += [f"‖S‖∞{tag}", f"‖KS‖∞{tag}", "modulus margin", "GM [dB]", "PM [deg]"]
    if has_full:
        head += ["loop (full)"]
    refs = {r.get("table2_full_reference") for r in rows} - {None}
    paper = has_full and bool(refs) and refs != {ref}  # the Table 2 span differs
    if paper:
        head += [f"Table 2 (full, / H2₀({sorted(refs)[0]})): used z / span"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    for r in rows:
        full = r.get("h2_ratio_full") or {}
        cells = [r["design"], r["setup"], str(r["controller"]), _f(r["objective"], 5)]
        cells += [pair(r["h2_ratio_rom"][s], full.get(s)) for s in sensors]
        cells += [pair(r.get("table2_rom"), None if paper else r.get("table2_full"))]
        cells += [
            pair(r["hinf_S"], r["hinf_S_full"]),
            pair(r["hinf_KS"], r["hinf_KS_full"]),
            _f(r["modulus_margin"]),
            _f(r["gain_margin_db"]),
            _f(r["phase_margin"]),
        ]
        if has_full:
            cells += [r.get("loop_full") or "-"]
        if paper:
            cells += [f"{_f(r.get('table2_full_used'))} / {_f(r.get('table2_full'))}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _matrix_md(K: dict) -> str:
    lines = ["```text"]
    with np.printoptions(precision=6, linewidth=100, suppress=False):
        for key in ("A", "B", "C", "D"):
            lines.append(f"{key} = " + np.array2string(np.array(K[key]), prefix=f"{key} = "))
    return "\n".join(lines + ["```"])


def _frequency_data_md(fm: dict, lqg_doc: dict | None, sensors: list[str]) -> list[str]:
    """The report section of a frequency-data full model: verdict, peaks, local H2."""
    e = fm["evaluation"]
    g = fm["grid"]
    parts = [("structured", e)] + (
        [("LQG", lqg_doc["full"])] if lqg_doc and lqg_doc.get("full") else []
    )
    lines = [
        "## Full model from frequency data",
        "",
        f"`{fm['path']}` (case {fm['case'] or '-'}, profile {fm['flow_profile'] or '-'}): "
        f"{g['n']} frequencies in [{_f(g['omega_min'])}, {_f(g['omega_max'])}] rad/time unit, "
        f"set-up {fm['setup']} (y = {fm['measurement']}). The closed loop is computed by "
        "algebra on the data (T^c = T_zw + T_zu K S T_yw, "
        + (
            "S = (I - T_yu K)^-1); stability by the generalized Nyquist criterion on "
            f"det(I - T_yu K) (plant with {fm['plant_unstable']} unstable poles)"
            if fm["setup"] == "feedback"
            else "S = I: y is blind to u in the design); with a stable plant the loop is "
            "stable iff K is, and the true loop through the measured T_yu is checked by "
            "the Nyquist criterion"
        )
        + "; norms on the grid only (peaks: lower bounds; local H2: band-limited).",
        "",
        "| controller | loop | ‖S‖ grid peak (at ω) | ‖KS‖ grid peak (at ω) | "
        + " | ".join(f"H2 {s}: open / K (ratio)" for s in sensors)
        + " | max_x H2(x)/H2₀ open / K |",
        "|" + "|".join("---" for _ in range(5 + len(sensors))) + "|",
    ]
    for name, d in parts:
        t2 = d.get("table2") or {}
        cells = [
            name,
            d["verdict"]
            + ("" if d["meaningful"] or d["stable"] is False else " (values valid only if stable)"),
            f"{_f(d['hinf_S'])} ({_f(d['hinf_S_frequency'])})",
            f"{_f(d['hinf_KS'])} ({_f(d['hinf_KS_frequency'])})",
        ]
        cells += [
            f"{_f(d['h2_open'][s])} / {_f(d['h2_closed'][s])} ({_f(d['h2_ratio'][s])})"
            for s in sensors
        ]
        cells += [f"{_f(t2.get('open'))} / {_f(t2.get('closed'))}"]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    for name, d in parts:
        end = d.get("n_factor_saving_end") or {}
        if end.get("name") is not None:
            per = ", ".join(f"{k} {_f(v)}" for k, v in (d.get("n_factor_saving") or {}).items())
            lines.append(
                f"* {name}: N-factor saving ln(max|T_zw| / max|T^c_zw|) = {_f(end['saving'])} "
                f"at {end['name']} (x = {_f(end['x'])}, the most downstream point)"
                + (f"; at the sensors: {per}" if per else "")
            )
    lines.append("")
    for name, d in parts:
        nyq = d.get("stability") or d.get("true_loop")
        if nyq is not None:
            what = "Nyquist" if d.get("stability") else "true loop (Nyquist)"
            lines.append(
                f"* {name}: {what} {nyq['verdict']}"
                + (
                    f", N = {nyq['winding']}, Z = {nyq['closed_loop_unstable']}"
                    if nyq.get("winding") is not None
                    else ""
                )
                + (f"; undetermined because: {'; '.join(nyq['reasons'])}" if nyq["reasons"] else "")
                + (f"; assumes: {'; '.join(nyq['assumptions'])}" if nyq.get("assumptions") else "")
                + "."
            )
        if d["stable"] is False:
            lines.append(f"* {name}: closed loop UNSTABLE: no closed-loop values are given.")
    prof = fm.get("profile")
    if prof:
        lines.append(
            f"* Local H2 along x on {len(prof['x'])} probes (x from {_f(prof['x'][0])} to "
            f"{_f(prof['x'][-1])}): `h2_along_x.png` (normalized by the uncontrolled value at "
            f"{sensors[0] if sensors else 'z1'}), values in result.json `full_model.profile`."
        )
    return lines + [""]


def _sensor_noise_md(nd: dict, sensors: list[str], full_kind: str | None) -> list[str]:
    """The report section of the noisy-estimation-sensor study (a short table)."""
    ref = sensors[0] if sensors else "z1"
    lines = [
        "## Noisy estimation sensor",
        "",
        f"White noise on the measurement (y_m = y + n, u = K y_m) of r.m.s. "
        f"**{_f(nd['noise_rms'])}** = {_f(nd['fraction'])} x the r.m.s. of y without control "
        f"({_f(nd['y_open_rms'])}, {nd['reference']}; ROM {_f(nd['y_open_rms_rom'])}), "
        f"w unit white noise; noise band |ω| <= {_f(nd['band'])} rad/time unit "
        f"({nd['band_source']}), two-sided PSD Φ_n = {_f(nd['noise_psd'])} per rad/s. "
        "Every r.m.s. value is over that band (state spaces: exact, frequency-limited "
        "Gramians; frequency data: trapezoid rule on the grid). nominal / noisy.",
        "",
        f"| controller | model | loop | u r.m.s. | y_m r.m.s. | {ref} r.m.s. (no control) | "
        f"max_x r.m.s.(x)/r.m.s.₀({ref}) |",
        "|---|---|---|---|---|---|---|",
    ]
    for label, part in nd["controllers"].items():
        name = {"structured": "structured", "lqg": "LQG"}.get(label, label)
        t2 = nd["table2"].get(label) or {}
        for model in ("rom", "full"):
            e = part.get(model)
            if not e:
                continue
            where = "ROM" if model == "rom" else f"full ({full_kind})"
            loop = {True: "stable", False: "UNSTABLE", None: "undetermined"}[e["stable"]]
            zs = (
                (
                    f"{_f(e['z_rms'].get(ref))} / {_f(e['z_rms_noisy'].get(ref))} "
                    f"({_f(e['z_open_rms'].get(ref))})"
                )
                if ref in e["z_rms"]
                else "-"
            )
            prof_model = "full" if (nd.get("profile") or {}).get("model") == "full model" else "rom"
            t2s = "-"
            if model == prof_model and t2.get("nominal") is not None:
                t2s = f"{_f(t2['nominal']['closed'])} / {_f((t2.get('noisy') or {}).get('closed'))}"
            lines.append(
                f"| {name} | {where} | {loop} | {_f(e['u_rms'])} / {_f(e['u_rms_noisy'])} | "
                f"{_f(e['y_rms'])} / {_f(e['y_rms_noisy'])} | {zs} | {t2s} |"
            )
    lines += [
        "",
        "Figures: `noise_psd.png` (PSDs of y_m and u, nominal and noisy sensor) and "
        "`noise_along_x.png` (local r.m.s. along x); numbers in result.json "
        "`robustness.sensor_noise`.",
        "",
    ]
    return lines


def report_md(
    doc: dict, structured: dict, lqg_doc: dict | None, sensors: list[str], unit: str
) -> str:
    """The text of ``report.md`` from the result document ``doc`` and the parts of its
    Table 2 rows (``structured``, ``lqg_doc``: the structured controller's and the LQG
    baseline's, with their full-model evaluations under ``full``)."""
    setup = doc["setup"]
    title = f"# {doc['problem']}: structured {setup} design"
    lines = [title, ""]
    if doc.get("description"):
        lines += [doc["description"], ""]
    figs = " ".join(f"![{Path(f).stem}]({f})" for f in doc["figures"])
    lines += [figs, ""]
    tag = "verified" if doc["verified"] else "**NOT verified** (best unverified start)"
    lines += [
        f"Problem file `{doc['problem_file']}`, fingerprint `{doc['problem_fingerprint'][:16]}`;"
        f" best start {doc['start']} ({tag}), objective **{_f(doc['objective'], 6)}**.",
        "",
        "## Summary (the paper's Table 2 row)",
        "",
    ]
    if doc.get("warnings"):
        lines[-2:-2] = ["**Warnings:**", ""] + [f"* {w}" for w in doc["warnings"]] + [""]
    rows = [_table2_row("structured", jsonable(structured), sensors, setup)]
    if lqg_doc is not None:
        rows.append(_table2_row("LQG", jsonable(lqg_doc), sensors, setup))
    lines += [_table2_md(rows, sensors), ""]
    ref = sensors[0] if sensors else "z1"
    lines += [
        f"`max_x H2(x)/H2₀({ref})`: the largest local H2 norm with control between the first "
        f"and the last performance sensor, over the uncontrolled H2 norm at {ref} (ROM: at "
        "the sensors; full model: the sensors and the points along x in that span, over the "
        "span of all the ROM set's sensors and normalized by the first of them, as in the "
        "paper's Table 2, when the problem uses a subset: then the last column gives the "
        "largest value over the sensors used / over that span).",
        "",
    ]
    fm_doc = doc.get("full_model") or {}
    if fm_doc.get("kind") == "frequency-data":
        lines += _frequency_data_md(fm_doc, lqg_doc, sensors)
    noise = (doc.get("robustness") or {}).get("sensor_noise")
    if noise:
        lines += _sensor_noise_md(noise, sensors, fm_doc.get("kind"))
    off = (doc.get("robustness") or {}).get("off_design")
    if off:
        lines += off_design_md(off)
    lines += ["## Requirements (exact norms)", ""]
    lines += ["| requirement | kind | channel | role | value | bound / weight | satisfied |"]
    lines += ["|---|---|---|---|---|---|---|"]
    for r in doc["requirements"]:
        bw = f"< {_f(r['bound'])}" if r["role"] == "constraint" else f"weight {_f(r['weight'])}"
        if r.get("region"):  # a pole requirement: value = largest relative violation
            bw = f"poles in {r['region']} (value: largest relative violation, <= 0 inside)"
        ok = {True: "yes", False: "**no**", None: "-"}[r["satisfied"]]
        lines.append(
            f"| {r['name']} | {r['kind']} | {r['channel']} | {r['role']} | {_f(r['value'], 6)} "
            f"| {bw} | {ok} |"
        )
    if lqg_doc is not None:
        lqg_vals = ", ".join(f"{k} = {_f(v)}" for k, v in lqg_doc["norms"].items())
        meets = "meets" if lqg_doc["meets_requirements"] else "does **not** meet"
        lines += [
            "",
            f"LQG (order {lqg_doc['order']}) on the same requirements: {lqg_vals} ({meets} them).",
        ]
    lines += ["", "## H2 norm per performance sensor (T_zw, unit white w)", ""]
    fm = doc.get("full_model")
    head = ["sensor", f"position {unit}".strip(), "no control (ROM)", "K (ROM)", "ratio (ROM)"]
    if fm:
        head += ["no control (full)", "K (full)", "ratio (full)"]
    if lqg_doc is not None:
        head += ["LQG ratio (ROM)"] + (["LQG ratio (full)"] if fm else [])
    lines += ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    pos = dict(zip(sensors, doc["family"]["positions"] or [None] * len(sensors), strict=True))
    rom = doc["rom"]
    for s in sensors:
        cells = [s, _f(pos[s]), _f(rom["h2_open"][s]), _f(rom["h2_closed"][s])]
        cells += [_f(rom["h2_ratio"][s])]
        if fm:
            e = fm["evaluation"]
            cells += [
                _f(e["h2_open"][s]),
                _f(e["h2_closed"][s]),
                _f(e["h2_ratio"][s]),
            ]
        if lqg_doc is not None:
            cells += [_f(lqg_doc["rom"]["h2_ratio"][s])]
            if fm:
                cells += [_f(lqg_doc["full"]["h2_ratio"][s])]
        lines.append("| " + " | ".join(cells) + " |")
    if fm and fm["kind"] == "frequency-data":
        e = fm["evaluation"]
        g = fm["grid"]
        lines += [
            "",
            f"Full model: frequency data `{fm['path']}` ({g['n']} frequencies in "
            f"[{_f(g['omega_min'])}, {_f(g['omega_max'])}], {fm['setup']}, y = "
            f"{fm['measurement']}): closed loop **{e['verdict']}**; grid peaks ‖S‖ = "
            f"{_f(e['hinf_S'])}, ‖KS‖ = {_f(e['hinf_KS'])} (lower bounds of the norms); local "
            "H2 norms band-limited to the grid.",
        ]
    elif fm:
        e = fm["evaluation"]
        lines += [
            "",
            f"Full model: {fm['kind']} ({fm['states']} states, {fm['setup']}): closed loop "
            f"{'stable' if e['stable'] else '**UNSTABLE**'} (max Re pole {_f(e['max_real'])}),"
            f" ‖S‖∞ = {_f(e['hinf_S'])}, ‖KS‖∞ = {_f(e['hinf_KS'])}.",
        ]
    lines += ["", "## Margins of L = -T_yu K", ""]
    mrows = []
    cons = {r["name"]: r["value"] for r in doc["requirements"]}
    lqg_cons = {k: as_float(v) for k, v in (lqg_doc or {}).get("norms", {}).items()}
    order, lqg_order = doc["structure"]["order"], (lqg_doc or {}).get("order")

    for name, m, o, obj, c in (
        ("structured (ROM)", doc["margins"], order, doc["objective"], cons),
        (
            "LQG (ROM)",
            (lqg_doc or {}).get("margins"),
            lqg_order,
            (lqg_doc or {}).get("objective"),
            lqg_cons,
        ),
        ("structured (full model)", (fm or {}).get("margins"), order, None, None),
        ("LQG (full model)", (lqg_doc or {}).get("margins_full"), lqg_order, None, None),
    ):
        if m:
            mrows.append(
                {
                    "name": name,
                    "order": o,
                    "objective": as_float(obj),
                    "constraints": c,
                    "margins": scalars(m),
                }
            )
    if doc["margins"] is None:
        lines += [
            "No loop in the design model: in the feedforward set-up the measurement is blind "
            "to the actuator (T_yu = 0), so S = 1 and the margins are not defined."
            + (
                " The full-model rows are the true loop: the small upstream T_yu of the "
                "geometry, which the design neglects (Nyquist plot)."
                if fm and fm.get("margins")
                else ""
            )
            + (
                " On the full model's data the true loop (through the measured T_yu of "
                f"{fm['measurement']}) is {fm['evaluation']['true_loop']['verdict']} (Nyquist "
                "plot of det(I - T_yu K))."
                if fm and (fm.get("evaluation") or {}).get("true_loop")
                else ""
            ),
            "",
        ]
    m = doc["margins"] or (fm or {}).get("margins")
    if mrows and m:
        lines.append(comparison_table(mrows))
        lines.append(
            f"Structured ({'ROM' if doc['margins'] else 'full model'}): phase crossover "
            f"{_f(m['phase_crossover'])}, gain crossover {_f(m['gain_crossover'])}, "
            f"‖S‖∞ = {_f(m['sensitivity_peak'])} at {_f(m['modulus_margin_freq'])} rad/time "
            f"unit; closed loop {'stable' if m['closed_loop_stable'] else '**unstable**'}; "
            "delays in time units."
        )
    st = doc["structure"]
    lines += ["", f"## Controller ({st['kind']}, order {st['order']}; u = K y)", ""]
    lines += [_matrix_md(doc["controller"])]
    b, tm = doc["batch"], doc["timings"]
    lines += [
        "",
        "## Batch and timings",
        "",
        f"{b['starts']} starts ({b['succeeded']} succeeded, {b['verified']} verified, "
        f"{b['errors']} errors, {b['resumed']} resumed) on {b['backend']}; "
        + ", ".join(f"{k} {_f(v, 3)} s" for k, v in tm.items())
        + ".",
        "",
    ]
    return "\n".join(lines)
