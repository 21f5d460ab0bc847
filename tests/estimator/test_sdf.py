"""SDFGen-like signed distance fields: grid, values, text format, Dex-Net's interpolation."""

import numpy as np
import pytest
import trimesh

from estimator.sdf import SignedDistanceField, build_sdf, format_sdf, parse_sdf

HALF = np.array([0.045, 0.0225, 0.009])  # a 9 x 4.5 x 1.8 cm box centred at the origin


def _box_distance(p: np.ndarray) -> np.ndarray:
    """Exact signed distance to the box [-HALF, HALF] (negative inside)."""
    q = np.abs(p) - HALF
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    return outside + np.minimum(q.max(axis=-1), 0.0)


@pytest.fixture(scope="module")
def box_sdf() -> SignedDistanceField:
    return build_sdf(trimesh.creation.box(2 * HALF))


def test_grid_is_sdfgens_cube_centred_on_the_box(box_sdf):
    assert box_sdf.shape == (100, 100, 100)
    assert box_sdf.resolution == pytest.approx(0.09 / 90, rel=1e-6)  # longest extent / (100 - 2 * 5)
    np.testing.assert_allclose(box_sdf.origin, -50 * box_sdf.resolution, rtol=1e-6)  # centre - 100 dx / 2
    # 5 cells between the box and the grid faces along its longest axis
    assert box_sdf.to_grid([[HALF[0], 0.0, 0.0]])[0, 0] == pytest.approx(95.0, abs=1e-4)


def test_values_are_exact_near_the_surface_and_signed_everywhere(box_sdf):
    idx = np.stack(np.meshgrid(*[np.arange(100)] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    exact = _box_distance(box_sdf.to_world(idx))
    got = box_sdf.data.reshape(-1)
    near = np.abs(exact) < 3 * box_sdf.resolution
    assert np.abs(got[near] - exact[near]).max() < 1e-6
    clear = np.abs(exact) > 1e-6
    assert np.array_equal(got[clear] < 0, exact[clear] < 0)
    far = ~near
    # away from the surface: an upper bound of the distance, within 3 cells of it (the sweep's far
    # field over-estimates by up to 2.76 cells on this box, in 0.2 % of the far cells)
    assert (np.abs(got[far]) >= np.abs(exact[far]) - 1e-6).all()
    assert (np.abs(got[far]) <= np.abs(exact[far]) + 3 * box_sdf.resolution).all()


def test_text_format_is_sdfgens():
    data = np.arange(24, dtype=np.float64).reshape(2, 3, 4)  # data[i, j, k] = 12 i + 4 j + k
    sdf = SignedDistanceField(data * 1e-3 - 0.0123456789, np.array([-0.05, 0.25, 1.5]), 0.00123456789)
    lines = format_sdf(sdf).splitlines()
    assert lines[:3] == ["2 3 4", "-0.05 0.25 1.5", "0.00123457"]
    values = [float(v) for v in lines[3:]]
    assert len(values) == 24
    # i fastest, then j, then k; 6 significant digits
    assert lines[3:6] == ["-0.0123457", "-0.000345679", "-0.00834568"]
    np.testing.assert_allclose(values[1], data[1, 0, 0] * 1e-3 - 0.0123456789, rtol=1e-5)
    np.testing.assert_allclose(values[2], data[0, 1, 0] * 1e-3 - 0.0123456789, rtol=1e-5)
    back = parse_sdf(format_sdf(sdf))
    assert back.shape == (2, 3, 4) and back.resolution == 0.00123457
    np.testing.assert_allclose(back.data, sdf.data, rtol=5e-6, atol=1e-12)


def test_parse_refuses_a_wrong_value_count():
    with pytest.raises(ValueError, match="23 values for a 2x3x4 grid"):
        parse_sdf("2 3 4\n0 0 0\n0.001\n" + "0.5\n" * 23)


def test_interpolation_follows_dexnet():
    data = np.zeros((4, 4, 4))
    data[1:3, 1:3, 1:3] = -1.0
    data[2, 2, 2] = 0.2
    data[3, 3, 3] = 0.7
    sdf = SignedDistanceField(data, np.zeros(3), 0.5)
    # trilinear between nodes
    assert sdf.interpolate(np.array([1.5, 2.0, 2.0])) == pytest.approx(-0.4)
    assert sdf.interpolate(np.array([2.0, 2.0, 2.25])) == pytest.approx(0.75 * 0.2 + 0.25 * 0.0)
    # on the last node a corner past the grid has weight 0
    assert sdf.interpolate(np.array([3.0, 3.0, 3.0])) == pytest.approx(0.7)
    # outside the grid: distance to the nearest near-surface node (|value| < 0.354) plus its value
    nearest = np.array([3.0, 0.0, 0.0])
    assert sdf.interpolate(np.array([4.5, 0.0, 0.0])) == pytest.approx(1.5 * 0.5 + data[tuple(nearest.astype(int))])
