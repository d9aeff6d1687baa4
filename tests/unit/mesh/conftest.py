"""The edge.mesh tests: PyMeshLab is imported only when a test runs, never at collection.

PyMeshLab's wheel ships its own libtbb.so.12 (interface 12050). Once that is loaded, a
process whose Numba has not yet started its thread pool finds it, warns that it is too old
(NumbaWarning, an error under ``filterwarnings = error``) and falls back. So Numba's pool is
started here, at collection, with the layer it would pick anyway, before any mesh test
loads PyMeshLab; and the tests skip on ``find_spec`` instead of importing the module.
"""

from __future__ import annotations

import numba

numba.get_num_threads()  # launches the pool now (see the module docstring)
