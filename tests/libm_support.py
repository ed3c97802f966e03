"""Whether this numpy's float64 transcendental functions give the C math library's bits.

The simulator's array paths (:func:`vehicle_sim.boat_model.step_boats`,
:meth:`asv_interface.frames.GeodeticOrigin.geodetic_from_enu_many`) do element-wise what the
one-vessel paths do with :mod:`math`. With numpy's default (libm-backed) float64 loops, as
on the machines this project is developed and tested on, they are the same floats bit for
bit, and the tests say so. A numpy build that dispatches float64 sin/cos/arctan2 to SIMD
code (e.g. AVX-512 SVML loops) may differ in the last bits, compounding over steps: there
the tests check agreement to 1e-9 (relative) instead of failing on a difference no boat can
feel.
"""

from __future__ import annotations

import math

import numpy as np

_FUNCTIONS = ((np.sin, math.sin), (np.cos, math.cos), (np.sqrt, math.sqrt),
              (np.arctan, math.atan))


def _probe() -> bool:
    x = np.random.default_rng(7).uniform(-1e4, 1e4, 4096)
    x = np.concatenate([x, x * 1e-4, [0.0, -0.0, math.pi, -math.pi, 1e-300]])
    for np_fn, math_fn in _FUNCTIONS:
        arg = np.abs(x) if np_fn is np.sqrt else x
        ref = np.array([math_fn(float(v)) for v in arg])
        if not np.array_equal(np_fn(arg), ref):
            return False
    y = x[::-1].copy()
    ref2 = np.array([math.atan2(float(a), float(b)) for a, b in zip(x, y, strict=True)])
    return bool(np.array_equal(np.arctan2(x, y), ref2))


NUMPY_IS_LIBM: bool = _probe()


def assert_same_floats(new: np.ndarray | float, ref: np.ndarray | float) -> None:
    """Equal floats where numpy is libm-backed (here; a zero's sign may differ: the batched
    WGS84 conversion gives -0.0 where the one-point one gives 0.0 for a point on the
    prime meridian at a -0.0 origin, the same fix), else to 1e-9 relative."""
    new_a, ref_a = np.asarray(new, dtype=float), np.asarray(ref, dtype=float)
    if NUMPY_IS_LIBM:
        assert np.array_equal(new_a, ref_a, equal_nan=True), (new_a, ref_a)
    else:
        assert np.allclose(new_a, ref_a, rtol=1e-9, atol=1e-12, equal_nan=True), (new_a, ref_a)
