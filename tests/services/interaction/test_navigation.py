"""The desktop view's navigation: each move checked by where it puts the head (through render's
own rig_navigate, the function that applies it) and where a scene point lands on the screen."""

import math

import numpy as np
import pytest

from protocol import messages as M
from protocol.camera import projection_from_tangents
from services.interaction import navigation as N
from services.render.viewer import rig_navigate

SIZE = (480, 300)
TANS = (
    -math.tan(math.radians(30)) * 1.6,
    math.tan(math.radians(30)) * 1.6,
    -math.tan(math.radians(30)),
    math.tan(math.radians(30)),
)
LO, HI = np.array([-100.0, -50.0, 0.0]), np.array([100.0, 50.0, 20.0])


def pose_at(head, frame: int = 1) -> M.Pose:
    proj = projection_from_tangents(TANS, 0.1, 1e6, "neg_one_to_one")
    view = np.linalg.inv(head)
    return M.Pose(
        frame, 0.0, head.ravel().tolist(), [view.ravel().tolist()], [proj.ravel().tolist()], [list(TANS)], *SIZE
    )


def look(eye, target) -> np.ndarray:
    return N.look_from(eye, np.asarray(target, float) - np.asarray(eye, float), [0, 0, 1])


def moved(head, move: M.RigMove) -> np.ndarray:
    return rig_navigate(np.eye(4), move, head=head) @ head


def screen(head, p) -> np.ndarray:
    e = np.linalg.inv(head) @ np.r_[p, 1.0]
    l, r, b, t = TANS
    u = (e[0] / -e[2] - l) / (r - l)
    v = (e[1] / -e[2] - b) / (t - b)
    return np.array([u * SIZE[0] - 0.5, (1 - v) * SIZE[1] - 0.5])


HEAD = look([0.0, -300.0, 150.0], [0.0, 0.0, 0.0])


def test_the_cursor_ray_goes_through_its_pixel():
    pose = pose_at(HEAD)
    o, d = N.cursor_ray(pose, 400.0, 50.0)
    assert np.allclose(o, HEAD[:3, 3]) and math.isclose(np.linalg.norm(d), 1.0)
    assert np.allclose(screen(HEAD, o + 123.0 * d), [400.0, 50.0], atol=1e-6)
    _, centre = N.cursor_ray(pose, SIZE[0] / 2 - 0.5, SIZE[1] / 2 - 0.5)
    assert np.allclose(centre, -HEAD[:3, 2], atol=1e-12)


def test_orbit_turns_about_the_pivot_which_stays_put_on_screen():
    pivot = np.array([10.0, 5.0, 2.0])
    before = screen(HEAD, pivot)
    h = moved(HEAD, N.orbit(100.0, 0.0, pivot))
    assert np.allclose(screen(h, pivot), before, atol=1e-6)
    assert math.isclose(np.linalg.norm(h[:3, 3] - pivot), np.linalg.norm(HEAD[:3, 3] - pivot))
    f0, f1 = -HEAD[:3, 2], -h[:3, 2]
    assert math.isclose(f1[2], f0[2], abs_tol=1e-12)  # level: only a turn about the vertical
    turn = math.degrees(math.atan2(f1[1], f1[0]) - math.atan2(f0[1], f0[0]))
    assert math.isclose(turn, -100 * N.ORBIT_DEG_PER_PX, abs_tol=1e-9)  # drag right: the view turns right
    up = moved(HEAD, N.orbit(0.0, -50.0, pivot))  # drag up: the view goes under, looks up more
    assert -up[:3, 2][2] > f0[2] and up[2, 3] < HEAD[2, 3]
    assert np.allclose(screen(up, pivot), before, atol=1e-6) and abs(up[2, 0]) < 1e-12  # no roll


def test_orbit_stops_with_the_view_straight_down():
    h = moved(HEAD, N.orbit(0.0, 10_000.0, [0.0, 0.0, 0.0]))
    assert np.allclose(-h[:3, 2], [0, 0, -1], atol=1e-9)
    assert np.allclose(h[:3, 3], [0, 0, np.linalg.norm(HEAD[:3, 3])], atol=1e-6)  # over the pivot
    again = moved(h, N.orbit(30.0, 500.0, [0.0, 0.0, 0.0]))  # further down: no flip, still turns
    assert np.allclose(-again[:3, 2], [0, 0, -1], atol=1e-9) and not np.allclose(again[:3, 0], h[:3, 0])


def test_pan_keeps_the_point_under_the_cursor():
    p = np.array([20.0, 10.0, 5.0])
    at = screen(HEAD, p)
    depth = float(np.dot(p - HEAD[:3, 3], -HEAD[:3, 2]))
    h = moved(HEAD, N.pan(pose_at(HEAD), 40.0, -25.0, depth))
    assert np.allclose(h[:3, :3], HEAD[:3, :3])
    assert np.allclose(screen(h, p), at + [40.0, -25.0], atol=1e-6)


def test_zoom_goes_towards_the_point_under_the_cursor_which_stays_put():
    pose = pose_at(HEAD)
    o, d = N.cursor_ray(pose, 100.0, 220.0)
    p = o + 250.0 * d
    h = moved(HEAD, N.zoom(pose, 100.0, 220.0, 1.0, 250.0))
    assert math.isclose(np.linalg.norm(p - h[:3, 3]), 250.0 * N.ZOOM_STEP)
    assert np.allclose(screen(h, p), [100.0, 220.0], atol=1e-6)
    out = moved(HEAD, N.zoom(pose, 100.0, 220.0, -1.0, 250.0))
    assert math.isclose(np.linalg.norm(p - out[:3, 3]), 250.0 / N.ZOOM_STEP)


def test_several_wheel_steps_on_one_pose_do_not_overshoot():
    nav = N.Navigator(LO, HI, hit=lambda o, d: o + 100.0 * d)
    pose = pose_at(HEAD)
    travel = sum(
        np.linalg.norm(nav.act("zoom", pose, {"steps": 3.0, "x": 240.0, "y": 150.0}).translate) for _ in range(10)
    )
    assert 90.0 < travel < 100.0  # ten events before render moved: still short of the surface


def test_fly_goes_where_the_view_looks_at_a_speed_set_by_the_scene():
    h = moved(HEAD, N.fly(pose_at(HEAD), [0, 1, 0], 0.5, 200.0))
    d = h[:3, 3] - HEAD[:3, 3]
    assert math.isclose(np.linalg.norm(d), 0.5 * N.FLY_EXTENT_PER_S * 200.0)
    assert np.allclose(d / np.linalg.norm(d), -HEAD[:3, 2])
    side = moved(HEAD, N.fly(pose_at(HEAD), [1, 0, 1], 1.0, 10.0))[:3, 3] - HEAD[:3, 3]
    assert np.dot(side, HEAD[:3, 0]) > 0 and side[2] > 0


def corners():
    return np.array([[x, y, z] for x in (LO[0], HI[0]) for y in (LO[1], HI[1]) for z in (LO[2], HI[2])])


@pytest.mark.parametrize("start", [HEAD, look([5000.0, 20.0, 10.0], [5100.0, 0.0, 0.0])], ids=["near", "far away"])
def test_fit_and_top_view_show_the_whole_scene(start):
    pose = pose_at(start)
    fit = moved(start, N.fit(pose, LO, HI))
    assert np.allclose(-fit[:3, 2], -start[:3, 2])  # the same way as before
    top = moved(start, N.top(pose, LO, HI))
    assert np.allclose(-top[:3, 2], [0, 0, -1]) and np.allclose(top[:3, 1], [0, 1, 0])  # north up
    for h in (fit, top):
        px = np.array([screen(h, c) for c in corners()])
        assert (px >= 0).all() and (px[:, 0] <= SIZE[0]).all() and (px[:, 1] <= SIZE[1]).all()
    px = np.array([screen(top, c) for c in corners()])
    assert px[:, 0].max() - px[:, 0].min() > 0.7 * SIZE[0]  # and fills the view


def test_the_orbit_pivot_is_the_pick_in_view_else_the_data_at_the_centre():
    centre_hit = np.array([1.0, 2.0, 3.0])
    nav = N.Navigator(LO, HI, hit=lambda o, d: centre_hit)
    pose = pose_at(HEAD)
    nav.act("drag", pose, {"what": "orbit", "held": True, "x": 10.0, "y": 10.0})
    assert np.array_equal(nav.anchor, centre_hit)
    nav.picked = np.array([30.0, 0.0, 0.0])  # in view
    nav.act("drag", pose, {"what": "orbit", "held": True, "x": 10.0, "y": 10.0})
    assert np.array_equal(nav.anchor, nav.picked)
    move = nav.act("orbit", pose, {"dx": 5.0, "dy": 0.0, "x": 15.0, "y": 10.0})
    assert move.pivot == [30.0, 0.0, 0.0]
    nav.picked = np.array([0.0, -1000.0, 0.0])  # behind the viewer
    nav.act("drag", pose, {"what": "orbit", "held": True, "x": 10.0, "y": 10.0})
    assert np.array_equal(nav.anchor, centre_hit)
    nav.act("drag", pose, {"what": "orbit", "held": False, "x": 10.0, "y": 10.0})
    assert nav.anchor is None
    missed = N.Navigator(LO, HI, hit=lambda o, d: None)  # no data along the ray: as far as the centre
    p = missed.target(pose, 240.0, 150.0)
    assert math.isclose(np.linalg.norm(p - HEAD[:3, 3]), np.linalg.norm(HEAD[:3, 3] - (LO + HI) / 2))
    with pytest.raises(ValueError, match="no pose"):
        nav.act("zoom", None, {"steps": 1.0, "x": 0.0, "y": 0.0})
