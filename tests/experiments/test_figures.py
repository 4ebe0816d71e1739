"""The experiments' figures: every axis names its quantity and unit, pixel plots keep the
screen's aspect, the error field is smooth and stays inside the touched area, one outlier does
not set the colour scale."""

import numpy as np

from jaxcal.experiments import figures as F


def test_the_error_field_is_a_weighted_mean_inside_the_touched_area():
    rng = np.random.default_rng(0)
    pts = rng.uniform([400, 300], [1500, 900], (200, 2))
    gx, gy = np.meshgrid(np.linspace(0, 1920, 49), np.linspace(0, 1080, 28))
    flat = F.smooth_error_field(pts, np.full(200, 3.0), gx, gy)
    inside = np.isfinite(flat)
    np.testing.assert_allclose(flat[inside], 3.0)  # a constant stays constant
    assert not inside[0, 0] and not inside[-1, -1] and inside.sum() > 100  # corners: no data
    spike = np.full(200, 2.0)
    spike[0] = 200.0  # one outlier touch
    field = F.smooth_error_field(pts, spike, gx, gy)
    assert np.nanmedian(field) < 2.5  # it does not lift the field around it everywhere


def test_figures_label_their_axes_with_units(tmp_path, saved):
    rng = np.random.default_rng(1)
    target = rng.uniform([400, 300], [1500, 900], (60, 2))
    touch = target + rng.normal(0, 10, (60, 2))
    touch[3] = np.nan  # a miss
    err = np.linalg.norm(touch - target, axis=1) * 0.27
    err[5] = 80.0  # an outlier
    F.fig_deviations(tmp_path / "a.png", target, touch, title="t", subtitle="60 targets")
    F.fig_contour(tmp_path / "b.png", target, err, title="t", subtitle="60 targets")
    F.fig_boxplot(tmp_path / "c.png", {"M3": err}, title="t", subtitle="60 targets")
    F.fig_joints(
        tmp_path / "d.png", {"2 s": rng.normal(0, 1, (60, 6))}, joints=tuple("abcdef"), title="t"
    )
    for fig in saved:
        for ax in fig.axes:
            label = ax.get_ylabel()
            assert "[" in label and "]" in label, label  # a unit on every y axis, bars too
    dev, contour, box, joints = (fig.axes[0] for fig in saved)
    for ax in (dev, contour):
        assert ax.get_xlabel() == "screen x [px]" and ax.get_ylabel() == "screen y [px]"
        assert ax.get_aspect() == 1.0
        assert "60 targets" in ax.get_title()  # which set it shows
    assert box.get_ylabel() == "2-D error [mm]"
    assert joints.get_ylabel() == "goal - read-back [deg of the joint]"
    bar = saved[1].axes[1]  # the contour's colour bar ends at the 95th percentile, not at 80
    assert bar.get_ylim()[1] < 20 and "worst 80.0 mm" in bar.get_ylabel()
