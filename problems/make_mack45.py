"""Write the paper's Mach 4.5 problem files (Table 2: Fb1z, Fb3z, Fb4z, Fb6z, Ff1z, Ff6z,
and the appendix C variant of Fb6z with a looser W_KS) for the shipped ROM sets
models/mack45_feedback.npz and models/mack45_feedforward.npz (models/make_mack45.py):

    python problems/make_mack45.py

Every file: minimize max_i ||T_{z_i w}||_2 over its sensors, s.t. ||W_S S||inf < 1 with
W_S = 0.5 (feedback) and ||W_KS KS||inf < 1, order-5 tridiagonal strictly proper stable
controller whose poles lie within 10 times the plant's resonant band (``pole_bound``; the
appendix C variant keeps its own disk), 8 starts, judged on models/mack45_responses.npz
(the full model's frequency data); the six-sensor designs add the noisy-sensor study (50 %
of the r.m.s. of y), and Fb6z and Ff6z the off-design full models present in models/
(``OFF_DESIGN``).

The paper gives no numbers for W_KS, only its role: a low-pass weight that limits the
low-frequency actuator activity, active there for the feedback design. It is set here from
the plant by a stated rule, so that it scales with any ROM set:

    W_KS(s) = (1/kappa) * omega_c / (s + omega_c),   omega_c = 0.05 (below the bands of
    both Mack modes, F ~ 0.12 and 0.2-0.35),

    kappa = 1 / max_omega |T_yu(i omega)|                  (feedback: the gain at which the
                                                            loop gain reaches 1),
    kappa = max_omega |T_z6y~| / max_omega |T_z6u|          (feedforward: the gain that
                                                            cancels z6's disturbance),

so |KS| <= kappa at low frequency, rising 20 dB per decade above omega_c. The appendix C
variant multiplies kappa by 10 (a higher |1/W_KS|); its first start is the Fb6z design
(``--ks10-initial results/mack45_fb6z/result.json``), feasible for the looser weight, so
that the variant's optimum is at most Fb6z's objective, as the paper's appendix finds
(with 5 % ROM sets random starts alone reached a worse local optimum: 0.3725 vs 0.3570),
and its controller poles are bounded (``ks10_max_frequency``: without it the solves run
away to fast poles). Measured on the shipped data (the default dissipation of the
deviation): no solve from that start improves on it, so the start reports the Fb6z design
itself (a verified given controller is kept); with the disk at 3 rad/time unit, which the
design's pole at 8.4 violates, the solve from it verifies at 0.731377, 0.30 % below Fb6z's
0.733569, as the appendix finds (docs/paper-comparison.md, section 5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mackopt.formats.romset import RomSet
from mackopt.synthesis.plant import resonant_band, romset_plant

here = Path(__file__).resolve().parent
MODELS = here.parent / "models"
OMEGA_C = 0.05
GRID = np.linspace(1e-3, 0.8, 4000)

#: off-design full models shipped as models/mack45_responses_<tag>.npz (models/make_mack45.py
#: --off-design): the six-sensor designs are judged on those present
OFF_DESIGN = ("U-5", "U+5", "rho-5", "rho+5")

TABLE2 = {
    "fb1z": ("feedback", ["z6"]),
    "fb3z": ("feedback", ["z1", "z4", "z6"]),
    "fb4z": ("feedback", ["z1", "z2", "z3", "z6"]),
    "fb6z": ("feedback", ["z1", "z2", "z3", "z4", "z5", "z6"]),
    "ff1z": ("feedforward", ["z6"]),
    "ff6z": ("feedforward", ["z1", "z2", "z3", "z4", "z5", "z6"]),
}


def _peak(sys) -> float:
    return float(np.max(np.abs(np.asarray(sys(1j * GRID)).ravel())))


def kappa(rs: RomSet) -> float:
    """The low-frequency |KS| allowance of the module doc for the ROM set ``rs``."""
    if rs.setup == "feedback":
        return 1.0 / _peak(rs.Tyu)
    z = rs.sensors[-1]
    return _peak(rs.Tzy(z)) / _peak(rs.Tzu(z))


def _matrix(M) -> str:
    return "[" + ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in M) + "]"


def initial_text(K: dict | None) -> str:
    """A ``[[starts.initial]]`` table of a controller ``{A, B, C, D}`` (full precision)."""
    if K is None:
        return ""
    rows = "".join(f"{m} = {_matrix(K[m])}\n" for m in ("A", "B", "C", "D") if m in K)
    return "# the first start: the Fb6z design (problems/make_mack45.py --ks10-initial)\n" + (
        f"[[starts.initial]]\n{rows}"
    )


#: the appendix C variant's bound on the controller poles (rad per time unit, the disk form of
#: docs/synthesis.md): ~10x the second-mode band; without it the looser W_KS lets the
#: solves run away to fast poles (0 of 4 starts verified). The disk is widened to contain
#: the first start's poles with a margin (``KS10_POLE_MARGIN``, :func:`ks10_max_frequency`)
#: so that the Fb6z design stays feasible and the comparison fair (on the shipped data its
#: fastest pole is at 8.4; on data made with ``--dissipation-of state`` the Fb6z design's
#: poles are below 1.4)
KS10_MAX_FREQUENCY = 3.0
KS10_POLE_MARGIN = 1.25


def ks10_max_frequency(initial: dict) -> float:
    """The variant's pole-disk radius for the first start ``initial`` (``A`` of its
    controller): ``KS10_MAX_FREQUENCY``, or ``KS10_POLE_MARGIN`` times its fastest pole's
    modulus when larger (rounded up to 0.1)."""
    fastest = float(np.abs(np.linalg.eigvals(np.asarray(initial["A"], dtype=float))).max())
    return max(KS10_MAX_FREQUENCY, float(np.ceil(10 * KS10_POLE_MARGIN * fastest)) / 10)


#: the bound on the controller's poles of every problem but the appendix C variant (which
#: keeps its own, ``ks10_max_frequency``): the disk ``|s| <= POLE_BAND_FACTOR * w_band``,
#: ``w_band`` the upper edge of the plant's resonant band (``resonant_band``, rad per time
#: unit). A pole beyond it is what the solver calls a run-away (its ``RUNAWAY_FACTOR``): a
#: decade above every frequency where the plant has dynamics to act on, where it only
#: approximates a feedthrough that the strictly proper structure excludes, so that without
#: the bound the optimum is approached with an unbounded pole and never attained
POLE_BAND_FACTOR = 10.0

#: iteration and wall-time budget of one solve: with the pole bound active the solves
#: converge, in up to ~750 IPOPT iterations (docs/paper-comparison.md)
SOLVER_BUDGET = "max_iter = 1000\nmax_wall_time_s = 900\n"


def pole_bound(rs: RomSet, zs: list[str]) -> float:
    """``POLE_BAND_FACTOR`` times the upper edge of the resonant band of the plant of the
    ROM set ``rs`` with the sensors ``zs`` (rad per time unit), rounded up to 3 digits."""
    band = resonant_band(romset_plant(rs, zs).A)[1]
    v = POLE_BAND_FACTOR * band
    digits = 2 - int(np.floor(np.log10(v)))
    return float(np.ceil(v * 10**digits) / 10**digits)


#: the Fb6z variant that bounds |KS| at every frequency as well (the W_KS above lets it grow
#: 20 dB per decade above omega_c, and Fb6z's margins are then set near omega ~ 1.2, where
#: they change by up to 59 % off design): docs/paper-comparison.md, "margins"
KS_ALL = 2.0


def problem_text(
    name: str,
    setup: str,
    zs: list[str],
    k: float,
    note: str = "",
    initial: dict | None = None,
    ks_all: float | None = None,
    poles: float | None = None,
) -> str:
    tag = ("Fb" if setup == "feedback" else "Ff") + name[2:4]
    h2 = "\n".join(f'[[requirement]]\nkind = "h2"\nchannel = "{z}"' for z in zs)
    ws = (
        '\n[[requirement]]\nname = "WS_S"\nkind = "hinf"\nchannel = "S"\nrole = "constraint"\n'
        "bound = 1.0\nleft_weight = 0.5              # |S| < 2 (6 dB)\n"
        if setup == "feedback"
        else ""
    )
    noise = (
        "\n# Noisy estimation sensor (the paper's figure 11): white noise of r.m.s. 50 % of the\n"
        "# r.m.s. of y without control, over the data grid.\n[robustness]\nsensor_noise = 0.5\n"
        if len(zs) == 6
        else ""
    )
    off = [t for t in OFF_DESIGN if (MODELS / f"mack45_responses_{t}.npz").exists()]
    if len(zs) == 6 and off and name in ("fb6z", "ff6z", "fb6z_kshf"):
        noise += (
            "\n# Off design (the paper's figures 10 and 12): the full model at +-5 % free-stream\n"
            "# velocity / density, sensors and actuator at the same physical positions.\n"
        )
        noise += "".join(
            f'[[robustness.off_design]]\nname = "{t}%"\n'
            f'path = "../models/mack45_responses_{t}.npz"\n'
            for t in off
        )
    solver = (
        "# bound on the controller's poles (problems/make_mack45.py: ks10_max_frequency)\n"
        f"[solver]\ncontroller_max_frequency = {ks10_max_frequency(initial)}\n"
        'max_frequency_form = "disk"\n\n'
        if initial is not None
        else ""
    )
    ks_text = (
        f"# |KS| <= {ks_all:g} at every frequency too (problems/make_mack45.py: KS_ALL)\n"
        f'[[requirement]]\nname = "KS_all"\nkind = "hinf"\nchannel = "KS"\n'
        f'role = "constraint"\nbound = {ks_all:g}\n\n'
        if ks_all is not None
        else ""
    )
    if poles is not None:
        ks_text += (
            f"# the controller's poles within {POLE_BAND_FACTOR:g} x the plant's resonant band"
            " (problems/make_mack45.py:\n# pole_bound)\n"
            '[[requirement]]\nname = "pole_band"\nkind = "controller_poles"\n'
            f"max_frequency = {poles:g}\n\n"
        )
        solver += f"[solver]\n{SOLVER_BUDGET}\n"
    zlist = ", ".join(zs)
    return f"""# The paper's {tag} design (Table 2; section 4.2, problem 4.1){note}
# on mackopt's own ROM set of the Mach 4.5 boundary layer (models/make_mack45.py;
# docs/paper-comparison.md):
#   minimize max_i ||T_ziw||_2 over {zlist}
#   s.t. {"||0.5 S||inf < 1, " if setup == "feedback" else ""}||W_KS KS||inf < 1,
# with an order-5, tridiagonal, strictly proper and stable controller; judged on the full
# linear model's frequency data at the sensors and 60 wall probes.
# Written by problems/make_mack45.py (W_KS from the ROM set, see there).

[problem]
name = "mack45_{name}"
description = "{tag}{note}: {setup} design with {zlist} on the Mach 4.5 ROM set"

[plant]
romset = "../models/mack45_{setup}.npz"
setup = "{setup}"
sensors = [{", ".join(f'"{z}"' for z in zs)}]

[controller]
structure = "tridiagonal"
order = 5
strictly_proper = true
stable = true

{h2}
{ws}
# W_KS = (1/kappa) omega_c/(s + omega_c): |KS| <= kappa = {k:.6g} at low frequency
[[requirement]]
name = "WKS_KS"
kind = "hinf"
channel = "KS"
role = "constraint"
bound = 1.0
left_weight = {{ num = [{OMEGA_C / k:.6g}], den = [1.0, {OMEGA_C:g}] }}

{ks_text}{solver}[objective]
combine = "max"

[starts]
count = 8
seed = 0
{initial_text(initial)}
[full_model]
kind = "frequency-data"
path = "../models/mack45_responses.npz"
{noise}"""


def main(argv: list[str] | None = None) -> None:
    import argparse
    import json

    p = argparse.ArgumentParser(description="write problems/mack45_*.toml")
    p.add_argument(
        "--ks10-initial",
        type=Path,
        default=None,
        metavar="RESULT",
        help="result.json of mack45_fb6z: its controller is the first start of "
        "the appendix C variant (feasible: the looser W_KS admits it)",
    )
    a = p.parse_args(argv)
    K0 = json.loads(a.ks10_initial.read_text())["controller"] if a.ks10_initial else None
    sets = {s: RomSet.load(MODELS / f"mack45_{s}.npz") for s in ("feedback", "feedforward")}
    ks = {s: kappa(rs) for s, rs in sets.items()}
    for name, (setup, zs) in TABLE2.items():
        path = here / f"mack45_{name}.toml"
        text = problem_text(name, setup, zs, ks[setup], poles=pole_bound(sets[setup], zs))
        path.write_text(text)
        print(f"wrote {path} (kappa {ks[setup]:.4g})")
    path = here / "mack45_fb6z_ks10.toml"
    text = problem_text(
        "fb6z_ks10",
        "feedback",
        TABLE2["fb6z"][1],
        10 * ks["feedback"],
        " with a 10x higher |1/W_KS| (appendix C)",
        K0,
    )
    path.write_text(text)
    print(f"wrote {path} (kappa {10 * ks['feedback']:.4g})")
    path = here / "mack45_fb6z_kshf.toml"
    path.write_text(kshf_text(ks["feedback"], pole_bound(sets["feedback"], TABLE2["fb6z"][1])))
    print(f"wrote {path} (|KS| <= {KS_ALL:g} at every frequency)")


def kshf_text(k: float, poles: float | None = None) -> str:
    """The Fb6z variant with ``|KS| <= KS_ALL`` at every frequency (and the controller's
    poles in ``|s| <= poles``)."""
    return problem_text(
        "fb6z_kshf",
        "feedback",
        TABLE2["fb6z"][1],
        k,
        f" with |KS| <= {KS_ALL:g} at every frequency",
        ks_all=KS_ALL,
        poles=poles,
    )


if __name__ == "__main__":
    main()
