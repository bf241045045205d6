"""Write the identified Ginzburg-Landau ROM sets shipped in models/ (docs/ginzburg-landau.md).

    python models/make_gl.py

Each set is identified (mackopt.ident, default IdentConfig) from the exact impulse responses
of the 440-state linearized Ginzburg-Landau model (mackopt.flow.ginzburg_landau, default
GLConfig; dt = 0.5, 1400 samples). The same files come from

    mackopt gl romset --setup feedback --out models/gl_feedback.npz
    mackopt gl romset --setup feedforward --out models/gl_feedforward.npz

They are the plants of problems/gl_feedback.toml and problems/gl_feedforward.toml.
"""

from pathlib import Path

from mackopt.flow.ginzburg_landau import GinzburgLandau

here = Path(__file__).resolve().parent
for setup in ("feedback", "feedforward"):
    res = GinzburgLandau.for_setup(setup).identify(command="python models/make_gl.py")
    path = here / f"gl_{setup}.npz"
    res.romset.save(path)
    errors = {k: f"{q.h2_error:.2g}" for k, q in res.quality.items()}
    print(f"wrote {path}: total order {res.romset.total_order}, H2 fit errors {errors}")
