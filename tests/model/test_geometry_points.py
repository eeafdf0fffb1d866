"""``model.geometry.world_points`` and ``centroid_offsets``: the compiled forms of the
engine's contact points and of their offsets from the centroid (``EngineRun.arrays``) give
the numpy expressions they replaced: to round-off for the points (the kernels may fuse a
product and a sum into one rounding, ``_jit``), bit for bit for the offsets (sums and a
division only)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coopmanip.model.geometry import centroid_offsets, world_points


@settings(max_examples=25)
@given(
    seed=st.integers(0, 2**32 - 1),
    k=st.integers(1, 40),
    m=st.one_of(st.integers(1, 12), st.sampled_from([100, 1000])),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
)
def test_world_points_and_offsets_equal_numpy(seed, k, m, scale):
    rng = np.random.default_rng(seed)
    q = rng.normal(0.0, scale, (k, 6))
    q[:, 2] = rng.uniform(-50.0, 50.0, k)
    rb = rng.normal(0.0, scale, (m, 2))
    c, s = np.cos(q[:, 2]), np.sin(q[:, 2])
    want = np.empty((k, m, 2))
    want[..., 0] = q[:, None, 0] + c[:, None] * rb[None, :, 0] - s[:, None] * rb[None, :, 1]
    want[..., 1] = q[:, None, 1] + s[:, None] * rb[None, :, 0] + c[:, None] * rb[None, :, 1]
    got = np.empty((k, m, 2))
    world_points(q, c, s, rb, got)
    # two roundings of the sum of the terms' magnitudes at most, per fused product
    eps = np.finfo(np.float64).eps
    mag = np.abs(q[:, None, 0:2]) + np.abs(rb).sum(axis=1)[None, :, None]
    assert np.all(np.abs(got - want) <= 4 * eps * mag)

    p_G = want.mean(axis=1)
    z_i, z_C = np.empty_like(want), np.empty((k, 2))
    centroid_offsets(want, q[:, 0:2], z_i, z_C)
    np.testing.assert_array_equal(z_i, want - p_G[:, None, :])
    np.testing.assert_array_equal(z_C, p_G - q[:, 0:2])
