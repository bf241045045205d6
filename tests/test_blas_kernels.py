"""Results do not depend on the BLAS kernel: the same computation in two subprocesses, with
OpenBLAS's own choice of kernel and with ``OPENBLAS_CORETYPE=Haswell``, agrees within the
error bound set by the conditioning of the problem (so the suite need not run twice)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_flow_ginzburg_landau import _resolvent_error_bound

from mackopt.flow.models.ginzburg_landau import GinzburgLandau

ROOT = Path(__file__).resolve().parent.parent
OMEGAS = np.linspace(0.0, 2.0, 9)

CODE = """
import sys
import numpy as np
from mackopt.flow.models.ginzburg_landau import GinzburgLandau
gl = GinzburgLandau.for_setup("feedback")
np.save(sys.argv[1], gl.frequency_response(np.linspace(0.0, 2.0, 9), "schur"))
"""


def _response(path: Path, coretype: str | None) -> np.ndarray:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])
    )
    env.pop("OPENBLAS_CORETYPE", None)
    if coretype is not None:
        env["OPENBLAS_CORETYPE"] = coretype
    subprocess.run(
        [sys.executable, "-c", CODE, str(path)],
        env=env,
        check=True,
        capture_output=True,
        timeout=120,
    )
    return np.load(path)


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="x86 kernels only")
def test_results_do_not_depend_on_the_blas_kernel(tmp_path):
    """The Ginzburg-Landau response by the Schur form (440 real states, non-normal) under
    OpenBLAS's own kernel and two forced ones: the differences stay below twice the
    forward-error bound ``n eps ||C|| ||x|| cond(i omega I - A)`` of one backward-stable
    solve (2.4e-9 of the response; measured below 2e-12 between the Haswell, Sandybridge,
    Nehalem and Prescott kernels)."""
    default = _response(tmp_path / "default.npy", None)
    bound = 2 * _resolvent_error_bound(GinzburgLandau.for_setup("feedback"), OMEGAS)
    assert default.shape == (9, 2, 2) and bound < 1e-8 * np.max(np.abs(default))
    # Sandybridge as well: on machines whose own choice is Haswell the comparison still
    # spans two kernels
    for core in ("Haswell", "Sandybridge"):
        other = _response(tmp_path / f"{core}.npy", core)
        assert np.max(np.abs(default - other)) <= bound, core
