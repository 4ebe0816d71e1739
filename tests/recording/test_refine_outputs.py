"""The refinement's outputs: a Rerun recording read back from its file (every view has data, the
blueprint is in it) and the figures (valid PNGs, axes with units, NaN cells and misses drawn)."""

import copy

import numpy as np
import pytest

import jaxcal
from jaxcal.errors import InvalidValueError, ShapeError
from jaxcal.recording.read import read_recording
from jaxcal.recording.refine_figures import error_map_figure, residual_figure, spectrum_figure
from jaxcal.recording.refine_views import TIMELINE, RefineRecorder, error_colors

NAMES = [
    "joint_offset[r_shoulder_z]",
    "joint_offset[r_elbow_y]",
    "screen_position.x",
    "screen_position.y",
    "pixel_pitch.x",
]
UNITS = ["rad", "rad", "m", "m", "-"]
GROUPS = ["joint_offset", "joint_offset", "screen_position", "screen_position", "pixel_pitch"]
RES = (1920, 1080)
N_TOUCH = 12


def touches(rng, shift_px):
    measured = rng.uniform([100, 100], [1800, 1000], (N_TOUCH, 2))
    predicted = measured + rng.normal(0, shift_px, (N_TOUCH, 2))
    measured[4] = np.nan  # a miss: predicted, nothing measured
    return measured, predicted


def read_back(path):
    """(id, {entity path: {column: non-null values}}, the blueprint's views) of a recording."""
    got = read_recording(path)
    return got["id"], got["entities"], got["views"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    rng = np.random.default_rng(0)
    path = tmp_path_factory.mktemp("rec") / "refine.rrd"
    rec = RefineRecorder(path, "test-refine-outputs", NAMES, UNITS, GROUPS)
    pitch = 2.7e-4
    rec.screen([0.3, -0.25, 0.0], [pitch, 0, 0], [0, pitch, 0], RES)
    p = len(NAMES)
    rec.iteration(0, 40.0, np.zeros(p), np.full(p, 0.02))
    k = 7
    rec.iterations(np.arange(1, k + 1), np.geomspace(20, 1, k), rng.normal(0, 0.01, (k, p)))
    rec.iterations([k + 1], [0.9], rng.normal(0, 0.01, (1, p)), np.full((1, p), 0.01))
    for stage, shift in (("before", 20.0), ("after", 2.0)):
        meas, pred = touches(rng, shift)
        err = np.linalg.norm(pred - meas, axis=1) * 0.27
        meas_w, pred_w = (np.c_[p * pitch, np.zeros(N_TOUCH)] for p in (meas, pred))
        if stage == "before":
            rec.touches(stage, meas, pred, err, meas_w, pred_w)
        else:  # the predicted fingertips alone
            rec.touches(stage, meas, pred, err, predicted_world=pred_w)
    nico = jaxcal.load_nico()
    refined = copy.deepcopy(nico.mj_model)
    refined.body_pos[refined.body("right_lower_arm").id] += [0.005, 0.0, 0.0]
    q = np.array([0.2, 0.3, 0.0, 1.0, 0.0, 0.1])
    rec.arms(nico, refined, q, nico.description.tool.site)
    gx, gy = np.meshgrid(np.arange(60.0, 1920, 120), np.arange(60.0, 1080, 120))
    p95 = rng.uniform(0.5, 8, gx.size)
    p95[3] = np.nan
    rec.error_map(np.c_[gx.ravel(), gy.ravel()], p95 / 2, p95)
    rec.close()
    return (path, k + 2, *read_back(path))


def test_the_recording_names_its_run(recording):
    path, _, rid, _, _ = recording
    assert rid == "test-refine-outputs"
    assert path.stat().st_size > 0


def test_cost_and_parameter_series_have_a_row_per_iteration(recording):
    _, n_iter, _, found, _ = recording
    assert len(found["/cost"]["Scalars:scalars"]) == n_iter
    assert TIMELINE in found["/cost"]["timelines"]
    for group in set(GROUPS):
        series = [e for e in found if e.startswith(f"/params/{group}/")]
        values = [e for e in series if not e.endswith(("/lower", "/upper"))]
        assert len(values) == GROUPS.count(group), series
        for e in values:
            assert len(found[e]["Scalars:scalars"]) == n_iter
            # the band only where standard deviations were given (iterations 0 and the last)
            assert len(found[e + "/lower"]["Scalars:scalars"]) == 2
            assert len(found[e + "/upper"]["Scalars:scalars"]) == 2


def test_parameters_are_shown_in_degrees_and_millimetres(recording):
    _, _, _, found, _ = recording
    names = {
        e: found[e]["SeriesLines:names"][0][0]
        for e in found
        if e.startswith("/params/") and "SeriesLines:names" in found[e]
    }
    assert any(n == "joint_offset[r_elbow_y] [deg]" for n in names.values()), names
    assert any(n == "screen_position.x [mm]" for n in names.values()), names
    assert any(n == "pixel_pitch.x [-]" for n in names.values()), names
    # the band at iteration 0: value 0 -+ 1.96 * 0.02 rad, in degrees
    lower = next(e for e in found if "r_elbow_y" in e and e.endswith("/lower"))
    assert found[lower]["Scalars:scalars"][0][0] == pytest.approx(-1.96 * 0.02 * 180 / np.pi)


def test_touches_of_both_stages_are_there_with_their_misses(recording):
    _, _, _, found, _ = recording
    for stage, root in (("before", "px"), ("before", "world"), ("after", "px")):
        positions = next(v for k, v in found[f"/{root}/{stage}/measured"].items() if "pos" in k)
        assert len(positions[0]) == N_TOUCH - 1
        arrows = next(v for k, v in found[f"/{root}/{stage}/residual"].items() if "vec" in k)
        assert len(arrows[0]) == N_TOUCH - 1
        assert f"/{root}/{stage}/misses" in found
    assert len(found["/world/after/predicted"]["Points3D:positions"][0]) == N_TOUCH
    assert "/world/after/measured" not in found
    for stage in ("before", "after"):
        assert len(found[f"/errors/{stage}_mm"]["Scalars:scalars"]) == N_TOUCH - 1  # no miss
        assert "touch" in found[f"/errors/{stage}_mm"]["timelines"]


def test_screen_arms_and_error_map_are_there(recording):
    _, _, _, found, _ = recording
    for entity in ("/world/screen/plane", "/world/screen/axes", "/px/screen"):
        assert entity in found, entity
    tips, hands = {}, {}
    for kind in ("nominal", "refined"):
        assert len(found[f"/world/arm/{kind}/right_palm/mesh"]["Mesh3D:vertex_positions"][0])
        hands[kind] = np.array(found[f"/world/arm/{kind}/right_palm"]["Transform3D:translation"])
        tips[kind] = np.array(found[f"/world/arm/{kind}/fingertip"]["Points3D:positions"][0][0])
    # the refined lower arm is 5 mm longer: its hand and fingertip move by 5 mm (a rigid shift)
    assert np.linalg.norm(tips["refined"] - tips["nominal"]) == pytest.approx(0.005, rel=1e-5)
    assert np.linalg.norm(hands["refined"] - hands["nominal"]) == pytest.approx(0.005, rel=1e-5)
    grid = found["/px/error_map"]["Points2D:positions"][0]
    assert len(grid) == 16 * 9 - 1  # the NaN cell is left out
    assert found["/px/error_map"]["Points2D:radii"][0][0] == pytest.approx(60.0)


def test_the_blueprint_opens_on_the_four_views(recording):
    _, _, _, _, views = recording
    assert ("3D", "/world") in views
    assert ("2D", "/px") in views
    assert ("TimeSeries", "/cost") in views
    assert {o for k, o in views if k == "TimeSeries" and o.startswith("/params/")} == {
        f"/params/{g}" for g in GROUPS
    }


def test_bad_inputs_are_named(tmp_path):
    with pytest.raises(ShapeError, match="differ in length"):
        RefineRecorder(tmp_path / "x.rrd", "bad", NAMES, UNITS[:2], GROUPS)
    rec = RefineRecorder(tmp_path / "y.rrd", "bad", NAMES, UNITS, GROUPS)
    with pytest.raises(InvalidValueError, match="before"):
        rec.touches("during", np.zeros((1, 2)), np.zeros((1, 2)), [0.0])
    with pytest.raises(ShapeError, match="columns"):
        rec.iteration(0, 1.0, np.zeros(2))
    rec.close()


def test_error_colours_use_a_fixed_scale():
    c = error_colors([0.0, 10.0, 50.0, np.nan])
    assert c.dtype == np.uint8 and c.shape == (4, 3)
    assert c[0, 2] > c[0, 0] and c[1, 0] > c[1, 2]  # blue at 0, red at the top
    np.testing.assert_array_equal(c[1], c[2])  # clipped above the scale


# -- figures ---------------------------------------------------------------------------------------
def is_png(path):
    import matplotlib.image

    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return matplotlib.image.imread(path).ndim == 3


def labels(fig):
    out = []
    for ax in fig.axes:
        out += [ax.get_xlabel(), ax.get_ylabel(), ax.get_title()]
    return [s for s in out if s]


def test_residual_figure(tmp_path, saved):
    rng = np.random.default_rng(1)
    meas, before = touches(rng, 20.0)
    after = meas + rng.normal(0, 2.0, meas.shape)
    after[4] = before[4]
    path = residual_figure(tmp_path / "res.png", meas, before, after, RES, pitch_mm=0.27)
    assert path == tmp_path / "res.png" and is_png(path)
    (fig,) = saved
    text = labels(fig)
    assert "screen x [px]" in text and "screen y [px]" in text
    assert "touch error [mm]" in text  # the one shared colour bar
    assert sum(t.startswith("before refinement") for t in text) == 1
    assert any(t.startswith("after refinement") and "mm" in t for t in text)
    ax = fig.axes[0]
    assert ax.get_ylim()[0] > ax.get_ylim()[1]  # y down, like screen pixels
    assert "miss (predicted)" in [t.get_text() for t in ax.get_legend().get_texts()]


def test_error_map_figure_leaves_nan_cells_blank(tmp_path, saved):
    gx, gy = np.linspace(0, 1920, 17), np.linspace(0, 1080, 10)
    mean = np.add.outer(gy / 500, gx / 1000)
    mean[2, 3] = np.nan
    p95 = 2 * mean
    p95[:, 0] = np.nan
    touches_px = np.array([[200.0, 300.0], [900.0, 500.0], [np.nan, np.nan]])
    path = error_map_figure(tmp_path / "map.png", gx, gy, mean, p95, touches_px, RES)
    assert is_png(path)
    text = labels(saved[0])
    assert "predicted touch error, mean [mm]" in text
    assert "predicted touch error, 95 % [mm]" in text
    assert "screen x [px]" in text
    # the rendered maps: the grid cells around a NaN node show the axes' background, the others
    # a colour (the mean's NaN node at (360, 240) px, the 95 % map's first column, x < 120 px)
    blank = painted(saved[0])
    assert blank(0, 360, 240) and blank(1, 360, 240) and blank(1, 60, 700)
    assert not blank(0, 60, 700) and not blank(0, 1500, 800) and not blank(1, 1500, 800)
    nothing = np.full_like(mean, np.nan)  # nothing reachable: no contours, no error
    assert is_png(error_map_figure(tmp_path / "none.png", gx, gy, nothing, nothing, [], RES))
    blank = painted(saved[1])
    for ax in (0, 1):
        assert all(blank(ax, x, y) for x in (60, 360, 1500) for y in (240, 700))
        assert "no reachable cell" in [t.get_text() for t in saved[1].axes[ax].texts]


def painted(fig):
    """``blank(ax, x, y)``: whether the rendered ``fig`` shows the background colour of its axes
    ``ax`` in the 5 x 5 display pixels at data point (x, y)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import to_rgba

    canvas = FigureCanvasAgg(fig)  # a closed figure keeps no canvas of its own
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())

    def blank(ax, x, y):
        a = fig.axes[ax]
        col, row = a.transData.transform((x, y))
        r, c = int(round(rgba.shape[0] - row)), int(round(col))
        patch = rgba[r - 2 : r + 3, c - 2 : c + 3, :3].astype(int)
        background = np.round(np.array(to_rgba(a.get_facecolor())[:3]) * 255)
        return bool(np.all(np.abs(patch - background) <= 1))

    return blank


def test_spectrum_figure_marks_zeros_and_the_prior(tmp_path, saved):
    s = np.array([30.0, 0.0, 4.0, 0.2, 1e-3])
    path = spectrum_figure(tmp_path / "spec.png", s, threshold=1.0)
    assert is_png(path)
    (fig,) = saved
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    assert "direction" in ax.get_xlabel() and "prior information" in ax.get_ylabel()
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("prior's information") for t in legend)
    assert any(t.startswith("zero (1") for t in legend)
    assert "3 of 5" in ax.get_title()
