"""The exported controller as a robot program uses it: written by ``gainbench export``, compiled with
the strict flags of issue 22 and called through ctypes.

``export_folder`` writes a design file's export; ``compile_controller`` builds it into a shared
library (a warning is an error: gcc's output is in the assertion) and loads it as a ``CController``.
Every library gets a file name of its own, since ``dlopen`` (and so ``ctypes.CDLL``) hands back the
library already loaded from the same path.
"""
from __future__ import annotations

import ctypes
import shutil
import subprocess
import tomllib
import uuid
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from gainbench.design.controller_c import HEADER_NAME, SOURCE_NAME, STRICT_C_FLAGS

__all__ = ["STRICT_FLAGS", "EXAMPLE_DESIGNS", "SATURATING", "CController", "compile_controller", "design_variant",
           "export_folder", "gcc"]

STRICT_FLAGS = STRICT_C_FLAGS
"""What issue 22 requires the export to compile under (plus ``-fPIC -shared`` for a library)."""

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
EXAMPLE_DESIGNS = {"paper_linear": "paper_linear.toml", "paper_nonlinear": "paper_nonlinear.toml",
                   "ur5": "ur5_linear.toml", "panda": "panda_linear.toml", "panda_mjcf": "panda_mjcf_linear.toml"}
"""The examples the export is tested on, by short name."""
SATURATING = {"torque_limits": [150.0, 40.0], "saturate": True}
"""[scenario] keys that make the paper's designs saturate: their first second exceeds these limits."""

_DOUBLES = ctypes.POINTER(ctypes.c_double)


def gcc() -> str:
    """The path of gcc, or skip the calling test (with the reason) when there is none.

    Returns
    -------
    str
        The compiler's path.
    """
    path = shutil.which("gcc")
    if path is None:
        pytest.skip("gcc is not installed: the exported C controller cannot be compiled")
    return path


def design_variant(example: str | Path, out: Path, scenario: dict | None = None,
                   controller: dict | None = None) -> Path:
    """A copy of the design file ``example`` named after ``out``'s stem, its [scenario] keys
    replaced by ``scenario`` (a shortened horizon drops a ``tail_start`` past it), its [controller]
    table by ``controller`` if given, its robot file's path made absolute.

    Parameters
    ----------
    example : str or Path
        The design file to copy, or a key of EXAMPLE_DESIGNS.
    out : Path
        The file to write.
    scenario : dict or None
        [scenario] keys to set.
    controller : dict or None
        The [controller] table to put in place.

    Returns
    -------
    Path
        ``out``.
    """
    if isinstance(example, str):
        example = EXAMPLES / EXAMPLE_DESIGNS[example]
    data = tomllib.loads(example.read_text())
    for key in ("urdf", "mjcf"):
        if key in data["robot"]:
            data["robot"][key] = str((example.parent / data["robot"][key]).resolve())
    data["name"] = out.stem
    data["scenario"].update(scenario or {})
    if data["scenario"].get("tail_start", 0.0) >= data["scenario"].get("horizon", 10.0):
        del data["scenario"]["tail_start"]
    if controller is not None:
        data["controller"] = controller
    out.write_text(tomli_w.dumps(data))
    return out


def export_folder(design_file: Path, out_dir: Path) -> Path:
    """The export of ``design_file`` written into ``out_dir`` (``gainbench export``'s work).

    Parameters
    ----------
    design_file : Path
        The design file (TOML).
    out_dir : Path
        The folder to write (created).

    Returns
    -------
    Path
        The folder, holding at least ``gainbench_controller.h`` and ``.c``.
    """
    from gainbench.design.controller_export import export_controller

    return Path(export_controller(design_file, out_dir, certificate=False).folder)


def _run(command: list[str], cwd: Path) -> None:
    done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, check=False)
    assert done.returncode == 0 and not done.stderr.strip() and not done.stdout.strip(), (
        f"{' '.join(command)} (in {cwd}) exited {done.returncode}:\n{done.stdout}{done.stderr}")


class CController:
    """The two functions of one compiled export, on numpy arrays.

    The arguments are copied into buffers this object owns (alive across every call), so a call
    passes pointers computed once.
    """

    def __init__(self, library: Path, n: int):
        self.library = library
        self.n = n
        self._lib = ctypes.CDLL(str(library))
        self._lib.gb_reference.argtypes = [ctypes.c_double, _DOUBLES, _DOUBLES, _DOUBLES]
        self._lib.gb_reference.restype = ctypes.c_int
        self._lib.gb_torque.argtypes = [_DOUBLES] * 6
        self._lib.gb_torque.restype = ctypes.c_int
        self._inputs = np.zeros((5, n))  # q, v, q_d, v_d, a_d
        self._reference = np.zeros((3, n))
        self._tau = np.zeros(n)
        self._in_ptrs = [row.ctypes.data_as(_DOUBLES) for row in self._inputs]
        self._ref_ptrs = [row.ctypes.data_as(_DOUBLES) for row in self._reference]
        self._tau_ptr = self._tau.ctypes.data_as(_DOUBLES)

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``gb_reference`` at time t (s).

        Parameters
        ----------
        t : float
            The time, s.

        Returns
        -------
        tuple of numpy.ndarray
            (q_d, v_d, a_d), copies.
        """
        status = self._lib.gb_reference(float(t), *self._ref_ptrs)
        assert status == 0, f"gb_reference returned {status}"
        return self._reference[0].copy(), self._reference[1].copy(), self._reference[2].copy()

    def torque(self, q, v, q_d, v_d, a_d, fill: float = 0.0) -> tuple[int, np.ndarray]:
        """``gb_torque`` at one state and reference.

        Parameters
        ----------
        q, v, q_d, v_d, a_d : array_like
            The joint positions (rad), velocities (rad/s) and the reference (rad, rad/s, rad/s^2).
        fill : float
            What tau holds before the call (so a test sees that the call wrote every entry).

        Returns
        -------
        status : int
            0, 1 when a torque was clipped, -1 when an input was not finite.
        tau : numpy.ndarray
            The torque, N m (a copy).
        """
        for row, value in zip(self._inputs, (q, v, q_d, v_d, a_d)):
            row[:] = value
        self._tau[:] = fill
        status = self._lib.gb_torque(*self._in_ptrs, self._tau_ptr)
        return int(status), self._tau.copy()


def compile_controller(folder: Path, n: int) -> CController:
    """Compile an export folder with exactly ``gcc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -fPIC
    -shared gainbench_controller.c -o <unique>.so -lm`` and load it (skips without gcc).

    Parameters
    ----------
    folder : Path
        The export folder.
    n : int
        The design's joints (checked against the header's ``GB_NUM_JOINTS``).

    Returns
    -------
    CController
        The loaded controller.
    """
    compiler = gcc()
    assert (folder / HEADER_NAME).is_file() and (folder / SOURCE_NAME).is_file(), sorted(folder.iterdir())
    assert f"#define GB_NUM_JOINTS {n}\n" in (folder / HEADER_NAME).read_text()
    library = folder / f"gb_controller_{uuid.uuid4().hex}.so"
    _run([compiler, *STRICT_FLAGS, "-fPIC", "-shared", SOURCE_NAME, "-o", library.name, "-lm"], folder)
    return CController(library, n)
