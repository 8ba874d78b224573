"""The measuring overlay in a whole run: two points picked through the API (autzen_trim, Oregon
State Plane feet, ~6e5..8e5 ft coordinates) show as markers at their projected pixels of the
screenshot, with the measurement's line between them; clearing the measurements removes them."""

from __future__ import annotations

import numpy as np
import pytest

from tests.live_run import build_autzen, png_rgb, start_run, stop_run, until, wait_drawn

PICKS = ([637148.02, 849062.46, 422.24], [636268.20, 849260.72, 427.92])  # README "Measuring"


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    proc, info, client, env = start_run(build_autzen(tmp_path_factory), base)
    yield {"proc": proc, "client": client, "info": info}
    stop_run(proc, info)


def _project(scene_pts, pos, yaw, pitch, size):
    """(row from the top, column) of scene points in the left eye, the way render projects them."""
    from services.render.hmd.optics import VIVE, eye_offset, head_matrix
    from services.render.pipeline import perspective

    view = np.linalg.inv(head_matrix(np.asarray(pos, np.float64), yaw, pitch) @ eye_offset(0, VIVE.ipd))
    proj = perspective(*VIVE.tangents[0], 0.05)
    w, h = size
    out = []
    for s in scene_pts:
        c = proj @ view @ np.r_[np.asarray(s, np.float64), 1.0]
        x, y = c[:2] / c[3]
        out.append((h - 1 - (y * 0.5 + 0.5) * h, (x * 0.5 + 0.5) * w))
    return np.asarray(out)


def _mask(img, color, tol=2):
    return np.abs(img - np.asarray(color)).max(axis=2) <= tol


def test_picked_points_show_markers_and_the_measurement_a_line(run):
    from services.render.pipeline.overlay import LINE_COLORS, MARKER_COLOR, MARKER_PX

    c, info = run["client"], run["info"]
    c.measure_clear()
    a, b = c.pick(PICKS[0]), c.pick(PICKS[1])
    sa, sb = np.asarray(a.scene), np.asarray(b.scene)
    mid = (sa + sb) / 2
    pos, yaw, pitch = [mid[0], mid[1], max(sa[2], sb[2]) + 1.2 * np.linalg.norm(sa - sb)], 0.0, -90.0
    c.pose(pos, yaw, pitch)
    wait_drawn(c, info)
    img = png_rgb(c.screenshot("left"))
    size = (img.shape[1], img.shape[0])
    pa, pb = _project([sa, sb], pos, yaw, pitch, size)

    def markers_at_both(img):
        rows, cols = np.nonzero(_mask(img, MARKER_COLOR))
        return all(np.hypot(rows - p[0], cols - p[1]).min(initial=1e9) <= 2.0 for p in (pa, pb))

    # the points alone (no measurement yet): two markers, at the projected pixels
    (img,) = until(
        lambda: (lambda im: (im,) if markers_at_both(im) else None)(png_rgb(c.screenshot("left"))),
        20,
        "markers at the picked points",
    )
    rows, cols = np.nonzero(_mask(img, MARKER_COLOR))
    near = np.minimum(np.hypot(rows - pa[0], cols - pa[1]), np.hypot(rows - pb[0], cols - pb[1]))
    assert (near <= MARKER_PX).all()  # no marker pixel anywhere else
    before = img
    # measuring them adds a line between the two markers
    m = c.measure(a, b)
    assert m.how == "quantized"

    def new_line(im):
        line = _mask(im, LINE_COLORS[0]) & ~_mask(before, LINE_COLORS[0])
        return (im,) if line.sum() > 5 else None

    (img,) = until(lambda: new_line(png_rgb(c.screenshot("left"))), 20, "the measurement's line")
    lr, lc = np.nonzero(_mask(img, LINE_COLORS[0]) & ~_mask(before, LINE_COLORS[0]))
    d = pb - pa
    q = np.c_[lr, lc] - pa
    t = q @ d / (d @ d)
    dist = np.abs(q[:, 0] * d[1] - q[:, 1] * d[0]) / np.linalg.norm(d)
    assert dist.max() <= 2.5 and ((t > -0.1) & (t < 1.1)).all()  # on the segment between the markers
    assert markers_at_both(img)
    until(
        lambda: (lambda k: k.get("overlay_points") == 2 and k.get("overlay_labels") == 1)(
            c.status().services["render"]["counters"]
        ),
        10,
        "render's heartbeat to count the points and the label",
    )
    # its distance as a label: white text just above the line's projected midpoint
    mid = np.round((pa + pb) / 2).astype(int)
    box = (slice(max(mid[0] - 30, 0), mid[0] + 1), slice(max(mid[1] - 40, 0), mid[1] + 41))
    text = (img[box] > 225).all(axis=2) & ~(before[box] > 225).all(axis=2)  # (its backdrop: test_labels)
    assert text.sum() > 20, text.sum()
    # clearing forgets points and measurements: the overlay goes
    c.measure_clear()
    until(lambda: not _mask(png_rgb(c.screenshot("left")), MARKER_COLOR).any(), 20, "the markers to go")


def test_overlay_off_hides_the_markers(run):
    from services.render.pipeline.overlay import MARKER_COLOR

    c = run["client"]
    assert c.config_get("overlay").value is True  # on by default
    c.measure_clear()
    a = c.pick(PICKS[0])
    s = np.asarray(a.scene)
    c.pose([s[0], s[1], s[2] + 600.0], 0.0, -90.0)
    until(lambda: _mask(png_rgb(c.screenshot("left")), MARKER_COLOR).any(), 20, "the marker")
    try:
        c.config_set("overlay", False)
        until(lambda: not _mask(png_rgb(c.screenshot("left")), MARKER_COLOR).any(), 20, "the marker to go")
        c.config_set("overlay", True)
        until(lambda: _mask(png_rgb(c.screenshot("left")), MARKER_COLOR).any(), 20, "the marker back")
    finally:
        c.config_set("overlay", True)
        c.measure_clear()
