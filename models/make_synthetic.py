"""Write the synthetic paper-size ROM set shipped in models/ (no flow solver involved).

    python models/make_synthetic.py

The models are synthetic (mackopt.synthesis.testcases.synthetic_noise_amplifier): a
narrow-band, lightly damped feedback set-up with six performance sensors and a total ROM
order of 130, built to have the paper's sizes. They stand in for the identified ROMs of the
Mach 4.5 case until the flow solver and the identification produce those.
"""

from pathlib import Path

from mackopt.synthesis.testcases import synthetic_noise_amplifier

here = Path(__file__).resolve().parent
rs = synthetic_noise_amplifier(6, "feedback", "paper", seed=0)
rs.meta.setdefault("provenance", {})
rs.meta["provenance"].update(
    {
        "tool": "mackopt.synthesis.testcases.synthetic_noise_amplifier",
        "command": "python models/make_synthetic.py",
        "note": "synthetic ROM set with the paper's sizes; not identified from a flow",
    }
)
rs.save(here / "synthetic_fb6.npz")
print(f"wrote {here / 'synthetic_fb6.npz'}: total order {rs.total_order}, sensors {rs.sensors}")
