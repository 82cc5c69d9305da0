"""numpy functions whose results do not depend on where their arrays sit in memory.

numpy 1.26 computes arctan2 (like arcsin, arccos, arctan, exp, log, tan, cbrt and power) with
AVX-512 SIMD loops, and falls back to a scalar loop that rounds about a third of its results the
other way in the last bit when an input may overlap the output. For a strided input (a column
such as `quat[:, 3]`) it counts the input's memory range in whole strides, past its last element,
so a freshly allocated output that the allocator happens to place right behind the input's array
takes the scalar loop: the same call on the same values gave two results, and about one clean in
ten on this machine moved by up to 2.4e-13 in its configurations. Contiguous inputs have an exact
range, which no other array overlaps.
"""

from __future__ import annotations

import numpy as np


def arctan2(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """np.arctan2(y, x) [rad], elementwise with broadcasting, on contiguous copies of strided inputs."""
    return np.arctan2(np.asarray(y, order="C"), np.asarray(x, order="C"))
