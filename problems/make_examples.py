"""Generate the small LFT plant files used by the example problems in this folder.

Run from anywhere: ``python problems/make_examples.py``. The files are tiny (a few KB); their
numbers are deterministic (the zip timestamps inside are not).

* ``minimal_plant.npz``: two lightly damped modes (a 4-state mass-spring system), with
  ``w = [d, n]`` (force disturbance, sensor noise), ``z = [pos, u]``, one sensor and one
  actuator. Its H2 optimum is the LQG controller (order 4), so a full order-4 controller
  can reach ``control.h2syn``'s norm: a check of the synthesis.
* ``noise_amp_plant.npz``: the paper's noise-amplifier feedback set-up built by
  ``noise_amplifier_plant`` from small made-up SISO ROMs, two performance sensors.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mackopt.synthesis.plant import LFTPlant, noise_amplifier_plant  # noqa: E402


def minimal_plant() -> LFTPlant:
    """A 4-state, two-mode plant whose H2 problem is regular (LQG-like)."""
    w1, z1, w2, z2 = 1.0, 0.05, 3.0, 0.02
    A = np.zeros((4, 4))
    A[0:2, 0:2] = [[0.0, 1.0], [-(w1**2), -2 * z1 * w1]]
    A[2:4, 2:4] = [[0.0, 1.0], [-(w2**2), -2 * z2 * w2]]
    B1 = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    B2 = np.array([[0.0], [1.0], [0.0], [-0.8]])
    C1 = np.array([[1.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    D11 = np.zeros((2, 2))
    D12 = np.array([[0.0], [0.3]])
    C2 = np.array([[1.0, 0.0, 1.0, 0.0]])
    D21 = np.array([[0.0, 0.1]])
    D22 = np.zeros((1, 1))
    return LFTPlant(A, B1, B2, C1, C2, D11, D12, D21, D22, w_names=["d", "n"], z_names=["pos", "u"])


def noise_amp_plant() -> LFTPlant:
    """The noise-amplifier feedback set-up with made-up second-order ROMs."""
    import control

    tf = control.tf
    Wy = tf([1.0], [1.0, 0.2, 1.0])
    Tyu = tf([0.5, 0.0], [1.0, 0.4, 1.44])
    Tzy = [tf([0.8], [1.0, 0.3, 1.1]), tf([0.5, 0.2], [1.0, 0.25, 0.9])]
    Tzu = [tf([0.6, 0.1], [1.0, 0.5, 1.3]), tf([0.4], [1.0, 0.6, 1.5])]
    return noise_amplifier_plant(Wy, Tzy, Tzu, Tyu, setup="feedback", sensor_names=["z1", "z2"])


def save(plant: LFTPlant, path: Path) -> None:
    """Write an LFT plant file with its signal names (string arrays, no pickle)."""
    np.savez(
        path,
        **plant.matrices(),
        w_names=np.array(plant.w_names),
        z_names=np.array(plant.z_names),
    )


def main() -> None:
    save(minimal_plant(), HERE / "minimal_plant.npz")
    save(noise_amp_plant(), HERE / "noise_amp_plant.npz")
    for name in ("minimal_plant.npz", "noise_amp_plant.npz"):
        print(f"wrote {HERE / name} ({(HERE / name).stat().st_size} bytes)")


if __name__ == "__main__":
    main()
