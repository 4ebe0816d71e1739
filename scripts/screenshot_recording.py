"""Open a Rerun recording in Rerun's own web viewer, in a headless Chromium, and take what a user
sees: the whole window as it opens, then each view of the recording's blueprint on its own, on
the timeline the viewer opens with (and on every other timeline the view's data live on). Fails
when a view shows nothing on the opening timeline, or when the viewer logs an error.

    python scripts/screenshot_recording.py RUN/recording.rrd --out DIR

Needs the viewer (rerun-sdk ships it: ``rerun --serve-web``), Chromium (Debian: ``apt-get install
chromium``) and playwright's Python package (``pip install playwright``; no browser download,
the system Chromium is launched). How it works: the recording is served once; after it has
streamed, a one-view blueprint per view is sent to the same viewer (the data stay loaded) and
the page is shot once it stops changing. A view is empty when all but a sliver of its pixels
below the title bar have the view's background colour. Writes ``DIR/overview.png``,
``DIR/NN-KIND-ORIGIN[-TIMELINE].png`` and ``DIR/views.json`` (per view: its file, whether
it showed data, the share of non-background pixels); exit status 1 names each failing view.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

CHROMIUM = "/usr/bin/chromium"
#: WebGL through SwiftShader: the headless machine has no GPU (../shared/hw_notes.md)
CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
#: a view shows data when more than this share of its pixels differ from its background
MIN_INK = 0.004
#: the viewer's top bar and a view's title bar [px of the viewport], left out of the ink count
TOP_PX, TITLE_PX = 40, 30
#: the viewer's own log lines that are errors (not the page's failed font or analytics fetches)
VIEWER_ERROR = re.compile(r"\bERROR\b|panicked|wgpu error", re.IGNORECASE)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_view_blueprint(view: dict, timeline: str):
    import rerun.blueprint as rrb

    cls = {
        "3D": rrb.Spatial3DView,
        "2D": rrb.Spatial2DView,
        "TimeSeries": rrb.TimeSeriesView,
        "BarChart": rrb.BarChartView,
        "TextDocument": rrb.TextDocumentView,
    }.get(view["kind"])
    if cls is None:
        raise SystemExit(f"view kind {view['kind']!r} is not known to this script")
    return rrb.Blueprint(
        cls(origin=view["origin"], name=view["name"]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=timeline, state="collapsed"),
    )


def ink(png: bytes) -> float:
    """The share of the view's pixels (below the top and title bars) unlike its background."""
    import io

    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)
    body = img[TOP_PX + TITLE_PX : -TITLE_PX, 4:-4].reshape(-1, 3)
    colours, counts = np.unique(body, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    return float(np.mean(np.abs(body - background).sum(axis=1) > 30))


def settle(page, min_wait_s: float, timeout_s: float, every_s: float = 1.5) -> bytes:
    """Screenshots until two in a row are the same (data streamed and drawn); the last one."""
    time.sleep(min_wait_s)
    last, start = None, time.monotonic()
    while True:
        png = page.screenshot()
        digest = hashlib.sha256(png).digest()
        if digest == last or time.monotonic() - start > timeout_s:
            return png
        last = digest
        time.sleep(every_s)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", text).strip("_") or "root"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("recording", type=Path, help="a .rrd file")
    ap.add_argument("--out", type=Path, required=True, help="folder for the screenshots")
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds for the first load")
    ap.add_argument("--chromium", default=CHROMIUM, help="the Chromium executable")
    ap.add_argument(
        "--size", default="1600x1000", help="the browser window, WIDTHxHEIGHT [px] (1600x1000)"
    )
    args = ap.parse_args(argv)
    try:
        width, height = (int(v) for v in args.size.lower().split("x"))
    except ValueError:
        ap.error(f"--size takes WIDTHxHEIGHT, e.g. 1600x1000: {args.size!r}")
    if not args.recording.is_file():
        ap.error(f"{args.recording} is not a file")
    if not Path(args.chromium).exists():
        ap.error(f"no Chromium at {args.chromium} (Debian: apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        ap.error("playwright's Python package is missing: pip install playwright")
    import rerun as rr

    from jaxcal.recording.read import read_recording

    got = read_recording(args.recording)
    if not got["views"]:
        ap.error(f"{args.recording}: the recording has no blueprint views")
    views = [
        {"kind": kind, "origin": origin, "name": name}
        for (kind, origin), name in zip(got["views"], got["view_names"])
    ]
    opening = got["timeline"] or "log_time"
    app_id, rec_id = got["application_id"], got["id"]
    timelines = {e: set(found["timelines"]) for e, found in got["entities"].items()}
    args.out.mkdir(parents=True, exist_ok=True)
    grpc, web = free_port(), free_port()
    server = subprocess.Popen(
        [sys.executable, "-m", "rerun", "--serve-web", "--port", str(grpc)]
        + ["--web-viewer-port", str(web), str(args.recording)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,  # `python -m rerun` runs the viewer's binary as its child
    )
    proxy = f"rerun+http://127.0.0.1:{grpc}/proxy"
    errors: list[str] = []
    report = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=args.chromium, headless=True, args=CHROMIUM_ARGS
            )
            page = browser.new_page(viewport={"width": width, "height": height})
            page.on(
                "console",
                lambda m: (
                    errors.append(m.text)
                    if m.type == "error" and VIEWER_ERROR.search(m.text)
                    else None
                ),
            )
            deadline = time.monotonic() + 30
            while True:  # the server needs a moment to listen
                try:
                    page.goto(f"http://127.0.0.1:{web}/?url={proxy}")
                    break
                except Exception:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(1)
            (args.out / "overview.png").write_bytes(settle(page, 10.0, args.timeout))
            # the blueprints go to the recording's own application and recording: another id
            # would open a new, empty recording in the viewer
            sender = rr.RecordingStream(app_id, recording_id=rec_id)
            sender.connect_grpc(proxy)
            for k, view in enumerate(views):
                under = [
                    tl
                    for e, tls in timelines.items()
                    if e == view["origin"] or e.startswith(view["origin"].rstrip("/") + "/")
                    for tl in tls
                ]
                for timeline in [opening, *sorted(set(under) - {opening})]:
                    sender.send_blueprint(one_view_blueprint(view, timeline), make_active=True)
                    png = settle(page, 1.5, 60.0)
                    tag = "" if timeline == opening else f"-{slug(timeline)}"
                    name = f"{k:02d}-{slug(view['kind'])}-{slug(view['origin'])}{tag}.png"
                    (args.out / name).write_bytes(png)
                    share = ink(png)
                    report.append(
                        {
                            **view,
                            "timeline": timeline,
                            "file": name,
                            "ink": round(share, 4),
                            "shows_data": share > MIN_INK,
                        }
                    )
                    print(f"{name}: {'data' if share > MIN_INK else 'EMPTY'} ({share:.3f})")
            sender.disconnect()
            browser.close()
    finally:
        # the whole process group: terminating only `python -m rerun` left its binary serving
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(10)
    (args.out / "views.json").write_text(json.dumps({"views": report, "errors": errors}, indent=1))
    empty = [r["file"] for r in report if r["timeline"] == opening and not r["shows_data"]]
    if empty or errors:
        for name in empty:
            print(f"empty on the opening timeline {opening!r}: {name}", file=sys.stderr)
        for line in errors:
            print(f"viewer error: {line}", file=sys.stderr)
        return 1
    print(f"{len(report)} screenshots in {args.out}: every view shows data on {opening!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
