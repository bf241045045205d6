"""The paper's robustness headline (section "performance robustness", figure 12d) on
mackopt's own Mach 4.5 model, end to end from the shipped files: the six-sensor feedforward
design beats the feedback one on the nominal flow, and loses to it when the free-stream
velocity changes by +-5 % (the controllers act out of phase once the convective delays
change): the feedforward controller then amplifies the disturbance (its local H2 norm above
the uncontrolled one at the same condition, by more than 20 %), while the feedback one keeps
the Table 2 level below the uncontrolled flow's; under +-5 % density both keep reducing it.
Fb6z's first start and Ff6z's first two from seed 1 (every start of either problem converges to
within 0.13 % of its batch's best, docs/paper-comparison.md: the designs do not depend on
which starts run; these take about 1.5 min)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mackopt.cli import main

ROOT = Path(__file__).resolve().parent.parent
PROBLEMS, MODELS = ROOT / "problems", ROOT / "models"
CONDITIONS = [
    t for t in ("U-5", "U+5", "rho-5", "rho+5") if (MODELS / f"mack45_responses_{t}.npz").exists()
]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for name, starts, seed in (("fb6z", 1, 0), ("ff6z", 2, 1)):
        d = tmp_path_factory.mktemp(name)
        argv = [
            "run",
            str(PROBLEMS / f"mack45_{name}.toml"),
            "--starts",
            str(starts),
            "--jobs",
            str(starts),
            "--seed",
            str(seed),
            "--out",
            str(d),
            "-q",
            "--no-lqg",
        ]
        assert main(argv) == 0
        out[name] = json.loads((d / "result.json").read_text())
    return out


def _pairs(runs, prefix: str):
    fb, ff = (runs[n]["robustness"]["off_design"] for n in ("fb6z", "ff6z"))
    out = []
    for cf, cb in zip(ff["conditions"], fb["conditions"], strict=True):
        assert cf["name"] == cb["name"]
        if cf["name"].startswith(prefix):
            out.append((cf["name"], cf, cb))
    return out


def test_velocity_changes_break_the_feedforward_design(runs):
    assert CONDITIONS == ["U-5", "U+5", "rho-5", "rho+5"], "the off-design data are shipped"
    fb, ff = (runs[n]["robustness"]["off_design"] for n in ("fb6z", "ff6z"))
    assert runs["fb6z"]["verified"] and runs["ff6z"]["verified"]
    # nominal: both below the uncontrolled level, feedforward better (paper 0.73 vs 0.92)
    nom_fb, nom_ff = fb["nominal"]["controllers"]["K"], ff["nominal"]["controllers"]["K"]
    assert nom_ff["table2"] < nom_fb["table2"] < 1
    assert nom_ff["amplification"] < 1 and nom_fb["amplification"] < 1
    velocity = _pairs(runs, "U")
    assert [n for n, _, _ in velocity] == ["U-5%", "U+5%"]
    for _, cf, cb in velocity:
        ef, eb = cf["controllers"]["K"], cb["controllers"]["K"]
        assert ef["stable"] is True and eb["stable"] is True, cf["name"]
        # feedforward: amplifies, and ends above the uncontrolled flow at that condition
        assert ef["amplification"] > 1.2, (cf["name"], ef)
        assert ef["table2"] > cf["open_table2"], (cf["name"], ef)
        # feedback: still below the uncontrolled flow, and better than feedforward
        assert eb["table2"] < cb["open_table2"], (cb["name"], eb)
        assert eb["table2"] < ef["table2"] and eb["amplification"] < ef["amplification"]
        # its loop keeps a margin (the modulus margin on the data)
        assert eb["margins"]["modulus_margin"] > 0.1


def test_density_changes_keep_both_designs_useful(runs):
    """+-5 % density (M and the delays unchanged, Re changed): both designs stay stable and
    below the uncontrolled flow at the same condition (Table 2 level and the H2 ratio at
    z6), and the feedforward design is no longer better than the feedback one (the paper:
    "no longer necessarily the case in off-design situations")."""
    density = _pairs(runs, "rho")
    assert [n for n, _, _ in density] == ["rho-5%", "rho+5%"]
    for name, cf, cb in density:
        for c in (cf, cb):
            e = c["controllers"]["K"]
            assert e["stable"] is True, name
            assert e["table2"] < c["open_table2"] and e["h2_ratio_end"] < 1, (name, e)
        assert cb["controllers"]["K"]["table2"] <= cf["controllers"]["K"]["table2"], name


def test_the_rom_sets_predict_the_full_model_closed_loop(runs):
    """The ROM sets are accurate enough for the closed loop, not only the open loop: the
    designs' local H2 norms at z1..z6 on the ROM match the full model's frequency data
    within 3 % (the 2 % ERA target of make_mack45.py; with 5 % ROMs Fb6z's z6 was 7 % low,
    docs/paper-comparison.md), and so does the Table 2 level, which for Fb6z is below the
    uncontrolled level at z1 over the whole span (the paper: 0.92 and 0.73)."""
    for name in ("fb6z", "ff6z"):
        r = runs[name]
        rom, full = r["rom"]["h2_closed"], r["full_model"]["evaluation"]["h2_closed"]
        for z in rom:
            assert rom[z] == pytest.approx(full[z], rel=0.03), (name, z, rom[z], full[z])
        ev = r["full_model"]["evaluation"]
        # over the design's sensors on both, then over the whole span z1..z6 (with probes)
        assert r["table2_rom"]["closed"] == pytest.approx(ev["table2_used"]["closed"], rel=0.03)
        assert ev["table2"]["closed"] < 1, (name, ev["table2"])
