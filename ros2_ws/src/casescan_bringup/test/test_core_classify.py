"""Points are assigned to the wall the design puts at their place, pockets and bosses included."""
import numpy as np

from casescan_bringup.core.coverage import INNER, OUTER, STRAY, classify_points
from casescan_planner.core.casing import paper_casing


def test_milled_pocket_floors_and_bosses_belong_to_the_outer_wall() -> None:
    """Exact samples of both walls of the featured paper casing are classified correctly."""
    casing = paper_casing(with_features=True)
    outer = casing.sample_surface('outer', spacing=0.004)
    inner = casing.sample_surface('inner', spacing=0.004)
    t = casing.design_thickness(outer.theta, outer.z)
    assert (t < casing.wall_thickness - 1e-4).any(), 'the casing must have milled pockets'
    assert (t > casing.wall_thickness + 1e-4).any(), 'the casing must have bosses'
    labels_out = classify_points(outer.points, casing)
    labels_in = classify_points(inner.points, casing)
    assert (labels_out == OUTER).all()
    assert (labels_in == INNER).all()


def test_far_points_are_stray() -> None:
    """Points well off both walls or beyond the ends are stray."""
    casing = paper_casing(with_features=True)
    r0 = casing.outer_radius(0.3)
    pts = np.array([[r0 + 0.05, 0.0, 0.3], [casing.inner_radius(0.3) - 0.05, 0.0, 0.3],
                    [r0, 0.0, casing.height + 0.05], [r0, 0.0, -0.05]])
    assert (classify_points(pts, casing) == STRAY).all()
