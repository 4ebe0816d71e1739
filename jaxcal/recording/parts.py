"""What the run recordings share: the timelines, the error colour scale, the recording id, the
blueprint (the viewer's layout) and the screen. See
:mod:`jaxcal.recording.run_recording`."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np

TIMELINE = "touch"
EPOCH = "epoch"
#: the phases of a run, in the order the blueprint lists them
PHASES = ("collection", "training", "refinement", "evaluation", "relocation")
#: the colour scale of touch errors: 0 mm (blue) .. this (red) and above [mm]
ERROR_SCALE_MM = 20.0
#: blue -> cyan -> green -> yellow -> red, for errors 0 .. 1 of the scale
_RAMP = np.array([[40, 70, 220], [0, 190, 220], [60, 200, 60], [240, 220, 0], [220, 30, 30]], float)


def error_colors(err_mm, scale_mm: float = ERROR_SCALE_MM) -> np.ndarray:
    """RGB colours (k, 3) uint8 of errors [mm] on the fixed scale 0 .. ``scale_mm``."""
    t = np.clip(np.nan_to_num(np.asarray(err_mm, float), nan=scale_mm) / scale_mm, 0, 1)
    x = t * (len(_RAMP) - 1)
    i = np.minimum(x.astype(int), len(_RAMP) - 2)
    f = (x - i)[:, None]
    return ((1 - f) * _RAMP[i] + f * _RAMP[i + 1]).round().astype(np.uint8)


def recording_id(name: str, when: datetime | None = None) -> str:
    """A run's recording id: its name and start time (UTC), e.g. ``m3-20261217-103000``."""
    return f"{name}-{(when or datetime.now(UTC)).strftime('%Y%m%d-%H%M%S')}"


def run_blueprint(phases=("collection",), extra_series=()):
    """The viewer layout: the simulator frame (left); the screen in pixels, the error per touch,
    the joints' goal minus read-back and (with a ``training`` phase) the final fit's training
    loss (right); ``extra_series``: more views (e.g. a refinement's) in a tab beside the
    training. Every view shows data on the timeline the viewer opens with (``touch``)."""
    import rerun.blueprint as rrb

    scale = f"colour: error 0 (blue) .. {ERROR_SCALE_MM:g} mm (red)"
    series = [
        rrb.TimeSeriesView(origin="/errors", name="2-D error per touch [mm]"),
        rrb.TimeSeriesView(origin="/joints", name="joint goal - read-back [deg of the joint]"),
    ]
    more = list(extra_series)
    if "training" in phases:
        # a bar chart, not the epoch series: a view shows data on the viewer's timeline only
        # (it opens on ``touch``), and a static chart is there on every timeline
        more.insert(
            0,
            rrb.BarChartView(
                origin="/training_chart", name="training loss per epoch of the final fit"
            ),
        )
    if more:
        series.append(rrb.Tabs(*more) if len(more) > 1 else more[0])
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name=f"simulator frame [m]; {scale}"),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/px", name=f"screen [px]: every touch; {scale}"),
                *series,
                row_shares=[3] + [2] * len(series),
            ),
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
    )


def log_screen(rr, rec, origin, u, v, resolution_px) -> None:
    """Log the screen (static) to ``rec``: its plane as a mesh and its pixel axes under
    ``world/screen``, from the pixel origin ``origin`` [m] and pixel axes ``u``, ``v`` [m/px]."""
    origin, u, v = (np.asarray(a, float) for a in (origin, u, v))
    w, h = resolution_px
    px = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    corners = origin + px[:, :1] * u + px[:, 1:] * v
    rec.log(
        "world/screen/plane",
        rr.Mesh3D(
            vertex_positions=corners,
            triangle_indices=[[0, 1, 2], [0, 2, 3]],
            albedo_factor=[40, 60, 110, 160],
        ),
        static=True,
    )
    rec.log(
        "world/screen/axes",
        rr.Arrows3D(
            origins=[origin] * 2,
            vectors=[u * w, v * h],
            labels=["px_x", "px_y"],
            colors=[[230, 60, 60], [60, 200, 60]],
        ),
        static=True,
    )
