"""Grasp centring on the observed cloud (policies/centring.py)."""

import numpy as np

from grasp_bench.grasp import GraspSet
from grasp_bench.policies.centring import centre_on_cloud

R_TOP_DOWN = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # columns: approach -z, closing +y


def lying_cylinder_top(radius=0.006, length=0.1, n=4000, seed=0):
    """The camera-visible upper half of a cylinder lying along x on the table (world frame, metres)."""
    rng = np.random.default_rng(seed)
    phi = rng.uniform(0.0, np.pi, n)
    return np.stack([rng.uniform(-length / 2, length / 2, n), radius * np.cos(phi), radius + radius * np.sin(phi)], axis=1)


def test_grasp_on_the_side_of_a_lying_cylinder_moves_to_its_axis():
    r = 0.006
    # A GraspNet label grasp: centred on the side surface point (y = r, at the equator), width twice the diameter.
    g = GraspSet.from_components([0.9], [4 * r], [0.01], R_TOP_DOWN[None], np.array([[0.0, r, r]]))
    out = centre_on_cloud(g, lying_cylinder_top(r))
    assert abs(out.translations[0, 1]) < 0.001  # on the axis, within a millimetre
    np.testing.assert_allclose(out.translations[0, [0, 2]], [0.0, r])  # moved only along the closing axis
    np.testing.assert_array_equal(np.delete(out.array, [13, 14, 15], axis=1), np.delete(g.array, [13, 14, 15], axis=1))


def test_grasp_with_nothing_between_its_jaws_stays():
    g = GraspSet.from_components([0.9], [0.02], [0.01], R_TOP_DOWN[None], np.array([[0.2, 0.2, 0.006]]))
    np.testing.assert_array_equal(centre_on_cloud(g, lying_cylinder_top()).array, g.array)
    np.testing.assert_array_equal(centre_on_cloud(g, np.zeros((0, 3))).array, g.array)


def test_fitted_width_is_the_objects_extent_and_stays_inside_the_original_jaws():
    r = 0.006
    g = GraspSet.from_components([0.9], [4 * r], [0.01], R_TOP_DOWN[None], np.array([[0.0, r, r]]))
    out = centre_on_cloud(g, lying_cylinder_top(r), fit_width=True)
    assert abs(out.widths[0] - 2 * r) < 0.001  # the diameter, not twice it
    lo, hi = out.translations[0, 1] - out.widths[0] / 2, out.translations[0, 1] + out.widths[0] / 2
    assert g.translations[0, 1] - g.widths[0] / 2 <= lo and hi <= g.translations[0, 1] + g.widths[0] / 2
    assert centre_on_cloud(g, lying_cylinder_top(r)).widths[0] == g.widths[0]  # off: the width is kept
