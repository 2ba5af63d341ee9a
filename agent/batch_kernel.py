"""The batch's time loop compiled (agent/batch_step.c): :mod:`dobdrive.agent.batch` uses it when it was built, and its
numpy loop otherwise.

``pip install`` compiles ``agent/batch_step.c`` when a C compiler is at hand
(setup.py: an optional extension, so an install without one still succeeds);
it has no Python API and is loaded with :mod:`ctypes`.  It steps each run
through all its samples with the arithmetic of the numpy loop of
:class:`dobdrive.agent.batch._Group` and :class:`dobdrive.agent.batch._Drives`; only the order of
the additions inside the two matrix products differs, so a row agrees with the
numpy loop's to rounding (tests/agent/test_batch_kernel.py: 1e-12 relative).
Set ``DOBDRIVE_BATCH_KERNEL=numpy`` to run the numpy loop although it is built.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os

import numpy as np

__all__ = ["available", "step_runs", "ROAD_FIELDS", "ZONE_FIELDS", "LIBRARY"]

LIBRARY = "dobdrive.agent._batch_step"  # the extension setup.py builds from agent/batch_step.c
# the per-drive road and zone descriptions step_runs reads (columns of its float tables)
ROAD_FIELDS = ("ds_m", "lap_m", "table_start", "table_last", "inverse_spacing_per_m")
ZONE_FIELDS = ("lap_m", "edge_start", "edge_count")

_INT, _FLOAT = ctypes.POINTER(ctypes.c_int64), ctypes.POINTER(ctypes.c_double)


class _Args(ctypes.Structure):
    """``batch_args`` of batch_step.c."""

    _fields_ = [(name, ctypes.c_int64) for name in ("runs", "n_p", "width", "n_z", "ring", "chunk_steps")] + [
        ("p_values", _FLOAT), ("m_ptr", _INT), ("m_cols", _INT),
        ("m_values", _FLOAT), ("m_of_run", _INT), ("drive_of_run", _INT), ("steps", _INT), ("act", _INT),
        ("sen", _INT), ("limits", _FLOAT), ("roads", _FLOAT), ("tables", _FLOAT), ("zones", _FLOAT),
        ("edges", _FLOAT), ("forces", _FLOAT), ("sum_y2", _FLOAT), ("max_y", _FLOAT), ("ended", _INT)]


_library = None


def available() -> bool:
    """True when the compiled loop was built (and not switched off by ``DOBDRIVE_BATCH_KERNEL=numpy``)."""
    return os.environ.get("DOBDRIVE_BATCH_KERNEL", "auto") != "numpy" and _load() is not None


def _load():
    """The loaded library, or None when it was not built."""
    global _library
    if _library is None:
        spec = importlib.util.find_spec(LIBRARY)
        _library = False
        if spec is not None and spec.origin:
            try:
                library = ctypes.CDLL(spec.origin)
            except OSError:
                return None
            library.batch_step_runs.argtypes = [ctypes.POINTER(_Args)]
            library.batch_step_runs.restype = ctypes.c_int
            _library = library
    return _library or None


def _entries(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The entries where any of the matrices (first axis: which) is not zero, row by row: (row pointer,
    columns, values of each matrix at them, shape (matrices, entries))."""
    nonzero = np.any(matrices != 0.0, axis=0)
    rows, cols = np.nonzero(nonzero)  # row-major: by row, then column
    pointer = np.zeros(matrices.shape[1] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=matrices.shape[1]), out=pointer[1:])
    return pointer, cols.astype(np.int64), np.ascontiguousarray(matrices[:, rows, cols])


def _pointer(array: np.ndarray, kind):
    return array.ctypes.data_as(kind)


def step_runs(plant, m, m_of_run, drive_of_run, steps, limits, act, sen, roads, tables, zones, edges, forces,
              chunk_steps: int):
    """Step every run through its samples; returns (sum of y^2 [m^2], max |y| [m], first unstable sample or -1).

    Parameters
    ----------
    plant : ndarray, shape (runs, n_p, n_p + 3)
        Each run's ZOH plant ``[A_p | B_u B_rho B_w]`` (B_rho per 1/m of curvature, B_w per N of wind).
    m : ndarray, shape (realisations, n_c + 1, n_c + 1)
        The controllers' ``[[A_c, B_c], [C_c, D_c]]``; ``m_of_run`` (runs,) picks each run's.
    drive_of_run : ndarray of int, shape (runs,)
        Each run's drive: its row of ``roads`` and ``zones``.
    steps, limits, act, sen : ndarray, shape (runs,)
        Samples to run, divergence limit [m], actuator and sensor delays [samples].
    roads : ndarray, shape (drives, 5)
        Per drive, :data:`ROAD_FIELDS`: V Ts [m], loop length [m] (0 for an open road), where its curvature
        table starts in ``tables``, the table's last interpolation index, 1 / table spacing [1/m].
    tables : ndarray
        The curvature tables [1/m], one after the other.
    zones : ndarray, shape (drives, 3)
        Per drive, :data:`ZONE_FIELDS`: zone lap [m] (0: none), where its edges start in ``edges`` (and its
        forces in ``forces`` [N]), how many edges (0: no crosswind).
    chunk_steps : int
        The numpy loop's chunk length [samples]: the sum of squares is added up per chunk as there.
    """
    library = _load()
    if library is None:
        raise RuntimeError("batch: the compiled loop was not built (agent/batch_step.c; reinstall with a C compiler)")
    count, n_p, width = plant.shape
    p_values = np.ascontiguousarray(plant, dtype=float)
    m_ptr, m_cols, m_values = _entries(m)
    ints = [np.ascontiguousarray(v, dtype=np.int64) for v in (m_of_run, drive_of_run, steps, act, sen)]
    floats = [np.ascontiguousarray(v, dtype=float) for v in (limits, roads, tables, zones, edges, forces)]
    sum_y2, max_y, ended = np.zeros(count), np.zeros(count), np.full(count, -1, dtype=np.int64)
    ring = int(max(ints[3].max(initial=0), ints[4].max(initial=0))) + 1
    keep = (p_values, m_ptr, m_cols, m_values, *ints, *floats, sum_y2, max_y, ended)
    args = _Args(count, n_p, width, m.shape[1], ring, chunk_steps,
                 *(_pointer(v, _FLOAT if v.dtype == float else _INT) for v in keep))
    if library.batch_step_runs(ctypes.byref(args)) != 0:
        raise MemoryError("batch: no memory for the compiled loop's work space")
    return sum_y2, max_y, ended
