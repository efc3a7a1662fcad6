"""Which implementation runs the hot paths: the compiled kernels of ``swarm/_kernels.c`` or NumPy.

The compiled kernels compute eq. (4)'s sum over each candidate's gain window
(:func:`swarm.gain.expected_gain`) and the probabilities of an updated window
(:func:`swarm.threatmap.probability`), about ten times faster than NumPy's scalar logarithms on
machines without AVX-512. They agree with the NumPy code, which stays the specification, to a few
ulp per cell (tested).

The install builds them when a C compiler is present and falls back to NumPy otherwise; setting the
environment variable ``SWARM_SEARCH_KERNELS=numpy`` before the import forces NumPy (to compare the
two, or to rule the kernels out).
"""

from __future__ import annotations

import os
from types import ModuleType

compiled: ModuleType | None
try:
    from swarm import _kernels as compiled
except ImportError:  # built without a C compiler: the NumPy path serves
    compiled = None

if os.environ.get("SWARM_SEARCH_KERNELS", "").strip().lower() == "numpy":
    compiled = None

COMPILED: bool = compiled is not None
"""Whether the compiled kernels serve this process."""
