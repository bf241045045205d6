"""The shipped Mach 4.5 files (docs/paper-comparison.md): the ROM sets identified from
mackopt's own linearized solver carry their provenance and fit errors, the full model's
frequency data match them (same sensors and positions), the problem files are what
problems/make_mack45.py writes from the ROM sets, and they load."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from mackopt.flow.ns.operator import NSConfig
from mackopt.formats.responses import load_responses
from mackopt.formats.romset import RomSet
from mackopt.problems import load_problem_file
from mackopt.synthesis.plant import resonant_band

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

ROOT = Path(__file__).resolve().parent.parent
MODELS, PROBLEMS = ROOT / "models", ROOT / "problems"
PAPER_Z = [933.2, 1029.4, 1125.6, 1317.9, 1510.2, 1766.7]  # docs/references.md, "Flow case"


@pytest.mark.parametrize("setup", ["feedback", "feedforward"])
def test_shipped_rom_sets_and_their_provenance(setup):
    rs = RomSet.load(MODELS / f"mack45_{setup}.npz")
    assert rs.setup == setup and rs.sensors == [f"z{i}" for i in range(1, 7)]
    assert rs.meta["sensor_positions"] == pytest.approx(PAPER_Z, abs=1e-9)
    prov = rs.provenance
    src = prov["data"]
    assert src["tool"] == "mackopt flow impulse" and src["profile"] == "default"
    assert src["n"] == 396032 and src["dt"] == 2.0 and src["samples"] == 1600
    assert src["commit"] and "flow impulse" in src["command"]
    # made with the solver's default dissipation form (of the deviation)
    assert src["dissipation_of"] == NSConfig().dissipation_of
    assert "make_mack45.py" in prov["command"]
    ident = rs.meta["identification"]
    assert ident["sampling"] == "bilinear" and ident["d2c"] == "tustin"
    # each ERA order is the smallest within the 2 % target (make_mack45.py) but where the
    # order cap stopped it; the continuous ROMs' errors: the test below
    assert ident["target_error"] == 0.02 and ident["wy_error"] <= 0.01  # make_mack45 --wy-tol
    for name, err in prov["era_errors"].items():
        order = rs.models[name].nstates
        assert err <= 0.02 + 1e-9 or order == ident["max_order"], (name, err, order)
    # the dead times removed from Tzu and Tzy are common to both (section 4.1)
    for s in rs.sensors:
        assert rs.delays[f"Tzu/{s}"] == rs.delays[f"Tzy/{s}"] >= 0


@pytest.mark.parametrize("setup", ["feedback", "feedforward"])
def test_continuous_roms_miss_their_data_only_by_the_onset_sample(setup):
    """The Tustin inverse of the ERA models is exact, so after its onset sample each shipped
    continuous ROM reproduces the (dead-time shifted) data it was identified from exactly as
    well as its ERA model: within the 2 % target but where the order cap stopped it. All
    that the strictly proper ROM misses beyond is the onset sample, which ERA fits with its
    free ``D_d``; the continuous feedthrough it implies is dropped (``D = 0``). That sample is
    the discrete dead-time cut (the shifted sequence starts inside the rise, e.g. the feedback
    Tzy/z1 at -0.086 of its peak), not a feedthrough of the flow: with it kept, the ROMs'
    ``|T_zy~ W_y|`` miss the full model's ``|T_zw|`` by more (feedback z1 1.21 -> 1.35 %,
    z2 1.29 -> 1.78 %; docs/identification.md). The whole-record errors the provenance
    reports (``fit_errors``, up to 3.06 % for that model) are recomputed here."""
    import importlib.util

    from mackopt.formats.identdata import IdentData
    from mackopt.ident import identify
    from mackopt.ident.quality import bilinear_samples_of

    # models/make_mack45.py, under a name apart from problems/make_mack45.py
    spec = importlib.util.spec_from_file_location("models_make_mack45", MODELS / "make_mack45.py")
    mk = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mk)
    rs = RomSet.load(MODELS / f"mack45_{setup}.npz")
    prov, ident = rs.provenance, rs.meta["identification"]
    run = ROOT / prov["command"].split()[-1]  # the kept run the set was made from
    args = mk.parser().parse_args([str(run)])
    data = IdentData.load(run / "impulse" / f"data-{setup}.npz")
    res = identify(data, mk.ident_config(args))
    assert sorted(res.responses) == sorted(prov["era_errors"])
    for name, (y, k0) in res.responses.items():
        assert k0 * data.dt == pytest.approx(rs.delays.get(name, 0.0), abs=1e-9), name
        y = y[k0:]
        g = bilinear_samples_of(rs.models[name], y.size, data.dt)
        after = float(np.linalg.norm((y - g)[1:]) / np.linalg.norm(y))
        whole = float(np.linalg.norm(y - g) / np.linalg.norm(y))
        assert after == pytest.approx(prov["era_errors"][name], rel=1e-6, abs=1e-9), name
        at_cap = rs.models[name].nstates == ident["max_order"]
        assert after <= ident["target_error"] + 1e-9 or at_cap, (name, after)
        assert whole == pytest.approx(prov["fit_errors"][name], rel=1e-6), name


def _rel_h2(G: np.ndarray, T: np.ndarray, om: np.ndarray) -> float:
    """Relative L2 distance of ``G`` from ``T`` on the grid ``om`` (trapezoid rule)."""
    return float(np.sqrt(np.trapezoid(np.abs(G - T) ** 2, om) / np.trapezoid(np.abs(T) ** 2, om)))


def test_full_model_data_match_the_rom_sets():
    r = load_responses(MODELS / "mack45_responses.npz")
    assert r["omegas"].size == 270 and r["omegas"][0] > 0 and r["omegas"][-1] == pytest.approx(3)
    assert r["inputs"] == ["w", "u"]
    pos = dict(zip(r["sensor_names"], r["sensor_x"], strict=True))
    for i, z in enumerate(PAPER_Z, start=1):
        assert pos[f"z{i}"] == pytest.approx(z, abs=1e-9)
    assert pos["y_ff"] == pytest.approx(801.2) and pos["y_fb"] == pytest.approx(885.7)
    assert sum(o.startswith("probe") for o in r["outputs"]) == 60
    # the ROM of T_yu against the data it was identified from (measured: 2.90 % over
    # the 270 frequencies, 1.14 % up to F = 0.6; the rest is above the band, where |T_yu|
    # is small; its time-domain fit: 2.06 %, ERA 1.76 %)
    rs = RomSet.load(MODELS / "mack45_feedback.npz")
    om = r["omegas"]
    T = r["T"][:, r["outputs"].index("y_fb"), r["inputs"].index("u")]
    G = np.asarray(rs.Tyu(1j * om)).ravel()
    assert _rel_h2(G, T, om) < 0.03


@pytest.mark.parametrize(("setup", "y"), [("feedback", "y_fb"), ("feedforward", "y_ff")])
def test_rom_disturbance_spectra_match_the_full_model(setup, y):
    """The ROM's uncontrolled spectrum at each performance sensor, ``|T_zy~ W_y|``, against
    the full model's ``|T_zw|`` (the frequency data, a second path: the ROMs are identified
    from the impulse samples in the time domain). ``W_y`` is a spectral factor, so only
    magnitudes compare. Bounds from the identification targets: ``|W_y|`` within 2 % of
    ``|T_yw|`` (its 1 % magnitude tolerance is relative to the peak; measured 1.4 % / 1.8 %),
    and each ``|T_zw|`` within 2 % (the apparent response's ERA target) + 2 % (``W_y``)
    (measured 1.2-3.2 %; with a 2 % W_y tolerance, order 8: up to 6.5 % at z6)."""
    r = load_responses(MODELS / "mack45_responses.npz")
    rs = RomSet.load(MODELS / f"mack45_{setup}.npz")
    om, iw = r["omegas"], r["inputs"].index("w")

    def data(name):
        return r["T"][:, r["outputs"].index(name), iw]

    W = np.abs(np.asarray(rs.Wy(1j * om)).ravel())
    assert _rel_h2(W, np.abs(data(y)), om) < 0.02
    for z in rs.sensors:
        G = np.abs(np.asarray(rs.Tzy(z)(1j * om)).ravel()) * W
        assert _rel_h2(G, np.abs(data(z)), om) < 0.04, z


def test_problem_files_are_written_from_the_rom_sets():
    sys.path.insert(0, str(PROBLEMS))
    try:
        import make_mack45 as mk
    finally:
        sys.path.pop(0)
    sets = {s: RomSet.load(MODELS / f"mack45_{s}.npz") for s in ("feedback", "feedforward")}
    for name, (setup, zs) in mk.TABLE2.items():
        text = (PROBLEMS / f"mack45_{name}.toml").read_text()
        bound = mk.pole_bound(sets[setup], zs)
        assert text == mk.problem_text(name, setup, zs, mk.kappa(sets[setup]), poles=bound)
        pf = load_problem_file(PROBLEMS / f"mack45_{name}.toml")
        assert [r.channel for r in pf.problem.requirements if r.kind == "h2"] == zs
        # the controller's poles within 10x the upper edge of the plant's resonant band
        (req,) = pf.problem.pole_requirements
        band = resonant_band(pf.problem.plant.A)[1]
        assert req.kind == "controller_poles" and req.max_frequency == bound
        assert 10 * band <= bound <= 10 * band * 1.01
        assert pf.full_model.kind == "frequency-data"
    k = mk.kappa(sets["feedback"])
    assert k == pytest.approx(1.0 / np.max(np.abs(sets["feedback"].Tyu(1j * mk.GRID))))
    ks10 = (PROBLEMS / "mack45_fb6z_ks10.toml").read_text()
    K0 = (tomllib.loads(ks10)["starts"].get("initial") or [None])[0]
    assert ks10 == mk.problem_text(
        "fb6z_ks10",
        "feedback",
        mk.TABLE2["fb6z"][1],
        10 * k,
        " with a 10x higher |1/W_KS| (appendix C)",
        K0,
    )
    pb = mk.pole_bound(sets["feedback"], mk.TABLE2["fb6z"][1])
    assert (PROBLEMS / "mack45_fb6z_kshf.toml").read_text() == mk.kshf_text(k, pb)
    pf = load_problem_file(PROBLEMS / "mack45_fb6z_kshf.toml")
    ks_all = [r for r in pf.problem.requirements if r.name == "KS_all"]
    assert len(ks_all) == 1 and ks_all[0].bound == mk.KS_ALL and pf.robustness.off_design


def test_ks10_starts_from_a_feasible_fb6z_design():
    """The appendix C variant's first start (a Fb6z design) meets the variant's looser
    constraints (exact norms), so its optimum is at most that design's objective."""
    import control

    from mackopt.synthesis.verify import verify

    pf = load_problem_file(PROBLEMS / "mack45_fb6z_ks10.toml")
    K0 = tomllib.loads((PROBLEMS / "mack45_fb6z_ks10.toml").read_text())["starts"]["initial"][0]
    v = verify(pf.problem, control.ss(K0["A"], K0["B"], K0["C"], K0["D"]))
    assert all(v.satisfied.values()), v.norms
    ws = next(r for r in v.norms if "KS" in r)
    assert v.norms[ws] < 0.2  # about 1/10 of the bound it met in Fb6z (<= 1)
    # and inside the variant's disk bound on the controller poles: 3 rad per time unit, or
    # wider by a margin when the design's fastest pole needs it (problems/make_mack45.py)
    bound = pf.problem.options.controller_max_frequency
    fastest = np.abs(np.linalg.eigvals(np.array(K0["A"]))).max()
    assert bound >= 3.0 and 1.25 * fastest <= bound


def test_two_independent_paths_agree_on_the_default_profile():
    """On the shipped default-profile data, two independent paths: the transform of the
    Crank-Nicolson impulse run (models/mack45_responses.npz) against direct sparse LU
    solves of (i omega I - A) q = B f on the same base flow
    (models/mack45_direct_responses.npz, `mackopt flow responses --profile default --omegas
    0.04,0.08,...,0.4 --probes 60` in the run's directory) at the 10 common frequencies:
    within 2e-4 of each channel's peak at the sensors (measured: 3.3e-5; on data made with
    ``--dissipation-of state``: 2.8e-5) and 1e-3 at the probes (1.3e-4), and pointwise within
    1 % at the sensors in the amplified band F in [0.2, 0.3] (6.8e-5)."""
    d = load_responses(MODELS / "mack45_direct_responses.npz")
    r = load_responses(MODELS / "mack45_responses.npz")
    assert d["profile"] == "default" and r["profile"].startswith("default (CN impulse")
    assert d["outputs"] == r["outputs"] and d["inputs"] == r["inputs"]
    assert np.allclose(d["probe_x"], r["probe_x"]) and np.allclose(d["sensor_x"], r["sensor_x"])
    k = [int(np.argmin(np.abs(r["omegas"] - w))) for w in d["omegas"]]
    assert np.allclose(r["omegas"][k], d["omegas"], atol=1e-12)
    Ti, Td = r["T"][k], d["T"]
    peak = np.abs(Td).max(axis=0, keepdims=True)
    sensors = [i for i, o in enumerate(d["outputs"]) if not o.startswith("probe")]
    err = np.abs(Ti - Td) / peak
    assert err[:, sensors].max() < 2e-4
    assert err.max() < 1e-3  # the probes near the outlet: their records' tails, 2.8e-3
    band = (d["omegas"] >= 0.2) & (d["omegas"] <= 0.3)
    rel = np.abs(Ti - Td)[band][:, sensors] / np.abs(Td)[band][:, sensors]
    assert rel.max() < 0.01


def _delay_change(om: np.ndarray, T: np.ndarray, T0: np.ndarray) -> float:
    """Change of the group delay of ``T`` from ``T0`` (one channel, same grid):
    ``-d arg(T conj T0) / d omega``, weighted by ``|T T0|`` over the band where both are
    above a tenth of their peaks (the phase of the product moves slowly on the grid even
    where each phase turns by more than pi per step)."""
    ph = np.unwrap(np.angle(T * np.conj(T0)))
    d = -np.gradient(ph, om)
    w = np.abs(T * T0)
    band = (np.abs(T) > 0.1 * np.abs(T).max()) & (np.abs(T0) > 0.1 * np.abs(T0).max())
    return float(np.sum((w * d)[band]) / np.sum(w[band]))


OFF_DESIGN = sorted(MODELS.glob("mack45_responses_*.npz"))


def test_off_design_data_are_the_nominal_sensors_at_other_conditions():
    """models/mack45_responses_<tag>.npz (the +-5 % free-stream velocity / density impulse
    runs): the nominal outputs, probes, sensor positions and grid; the flow case they
    name; and the physics the paper describes (figure 12a): a velocity change alters the
    convective delay w -> z6 in the nominal time unit by about tau0 (1/(1 + dU) - 1), tau0 =
    (x_z6 - x_w)/c ~ 1960 at c ~ 0.9 (measured: +129 for U - 5 %, -114 for
    U + 5 %, i.e. +6.6 % and -5.8 % of tau0, expected +5.3 % and -4.8 %), a density change
    hardly (|change| < 1 % of tau0; measured +0.58 % for rho - 5 %, -0.63 % for rho + 5 %). The
    problem files Fb6z and Ff6z judge their designs on each of them."""
    nom = load_responses(MODELS / "mack45_responses.npz")
    iw, iz = nom["inputs"].index("w"), nom["outputs"].index("z6")
    sx = dict(zip(nom["sensor_names"], nom["sensor_x"], strict=True))
    tau0 = (sx["z6"] - 4.1) / 0.9
    for p in OFF_DESIGN:
        tag = p.stem.split("_")[-1]  # U-5, rho+5
        r = load_responses(p)
        assert f"[{tag}%]" in r["case"], (p, r["case"])
        for key in ("outputs", "inputs", "sensor_names"):
            assert list(r[key]) == list(nom[key]), key
        for key in ("omegas", "probe_x", "sensor_x"):
            assert np.allclose(r[key], nom[key]), key
        assert np.all(np.isfinite(r["T"])) and not np.allclose(r["T"], nom["T"])
        dtau = _delay_change(r["omegas"], r["T"][:, iz, iw], nom["T"][:, iz, iw]) / tau0
        change = float(tag[tag.index("-") if "-" in tag else tag.index("+") :]) / 100
        if tag.startswith("U"):
            expect = 1.0 / (1.0 + change) - 1.0
            assert 0.5 < dtau / expect < 1.5, (tag, dtau, expect)
        else:
            assert abs(dtau) < 0.01, (tag, dtau)
    for name in ("fb6z", "ff6z"):
        pf = load_problem_file(PROBLEMS / f"mack45_{name}.toml")
        assert sorted(pf.robustness.off_design) == sorted(
            f"{p.stem.split('_')[-1]}%" for p in OFF_DESIGN
        )


def _phase_delay(omegas, T, omega: float) -> float:
    """``-arg T(i omega) / omega`` with the phase unwrapped from omega -> 0 (time units)."""
    ph = np.unwrap(np.angle(T))
    return float(-np.interp(omega, omegas, ph) / omega)


def test_off_design_actuator_to_sensor_delay_changes_like_the_papers():
    """docs/references.md, "Robustness (off design)": under +-5 % U_inf the delay of T_yu (actuator
    -> y_fb)
    changes by 3.4 % / 3.9 % in the paper. Ours, as the phase delay of the full model's
    T_yu at the centre of the control band (F = 0.27, band [0.225, 0.324]): +3.6 % for
    U - 5 % and -2.8 % for U + 5 % (a purely convective delay would change by +5.3 % /
    -4.8 %: part of it is the actuator's and sensor's extent); density +-5 %: < 1 % (+0.5 %,
    0.0 %)."""
    tags = {p.stem.split("_")[-1] for p in OFF_DESIGN}
    assert {"U-5", "U+5", "rho-5", "rho+5"} <= tags
    nom = load_responses(MODELS / "mack45_responses.npz")
    iy, iu = nom["outputs"].index("y_fb"), nom["inputs"].index("u")
    tau0 = _phase_delay(nom["omegas"], nom["T"][:, iy, iu], 0.27)
    assert 20 < tau0 < 60  # 18.5 delta0* from the actuator's centre to y_fb, c ~ 0.6
    change = {}
    for tag in tags:
        r = load_responses(MODELS / f"mack45_responses_{tag}.npz")
        change[tag] = _phase_delay(r["omegas"], r["T"][:, iy, iu], 0.27) / tau0 - 1
    # the paper's size (3.4 / 3.9 %) within a percentage point, and the right sign
    assert 0.024 < change["U-5"] < 0.049 and -0.049 < change["U+5"] < -0.024, change
    assert abs(change["rho-5"]) < 0.01 and abs(change["rho+5"]) < 0.01, change
