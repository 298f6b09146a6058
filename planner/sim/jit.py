"""Access to the compiled kernels (numba), with the numpy code as the fallback.

The kernel modules (:mod:`~stringfold.planner.sim.prism_kernels`,
:mod:`~stringfold.planner.sim.collision_kernels`) import numba at their top; callers get
them through :func:`kernels`, which imports them on first use (numba's import takes about
0.4 s that commands without a motion do not pay) and gives None where numba is not
installed or ``STRINGFOLD_NO_NUMBA`` is set. The numpy code then runs: the same formulas,
several times slower.
"""
from __future__ import annotations

import importlib
import logging
import os

log = logging.getLogger(__name__)

__all__ = ["kernels"]

_loaded: dict = {}


def kernels(name: str):
    """The kernel module ``name`` of this package ("prism_kernels", "collision_kernels"),
    or None (see the module docstring)."""
    if name not in _loaded:
        mod = None
        if not os.environ.get("STRINGFOLD_NO_NUMBA"):
            try:
                mod = importlib.import_module(f"{__package__}.{name}")
            except ImportError as exc:
                log.info("compiled kernels unavailable (%s): numpy code runs instead", exc)
            except Exception as exc:  # noqa: BLE001 - e.g. numba finds no writable cache folder
                log.warning("compiled kernels %s unavailable (%s): the slower numpy code runs "
                            "instead (NUMBA_CACHE_DIR names a writable folder for them)", name, exc)
        _loaded[name] = mod
    return _loaded[name]
