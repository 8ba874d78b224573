"""The lod service's fallback selection: frustum, detail culling, shared budget, resident split."""
import numpy as np

from protocol import messages as M
from protocol.config import defaults
from protocol.dataset import NodeTable
from services.lod.service import simple_select
from services.render.hmd.optics import VIVE, eye_offset, head_matrix, projection


def tree() -> NodeTable:
    # root [0,100]^2 split at x=50 into two leaves
    lo = np.array([[0, 0, 0], [0, 0, 0], [50, 0, 0]], float)
    hi = np.array([[100, 100, 10], [50, 100, 10], [100, 100, 10]], float)
    return NodeTable(parent=np.array([-1, 0, 0]), child_lo=np.array([1, -1, -1]), child_hi=np.array([2, -1, -1]),
                     depth=np.array([0, 1, 1]), split_axis=np.array([0, -1, -1]), split_value=np.array([50.0, np.nan, np.nan]),
                     bbox_min=lo, bbox_max=hi, own_count=np.array([100, 1000, 1000]), subtree_count=np.array([2100, 1000, 1000]),
                     spacing=np.array([5.0, 1.0, 1.0]), file=np.zeros(3, int), batch=np.arange(3))


def pose(position, yaw, pitch) -> M.Pose:
    head = head_matrix(position, yaw, pitch)
    views = [np.linalg.inv(head @ eye_offset(e, 0.063)).ravel().tolist() for e in (0, 1)]
    projs = [projection(VIVE.tangents[e]).ravel().tolist() for e in (0, 1)]
    return M.Pose(1, 0.0, head.ravel().tolist(), views, projs, list(VIVE.tangents), 162, 180)


def test_looking_at_the_left_half_selects_it_and_splits_resident():
    cfg = defaults()
    p = pose([25, -30, 20], 0.0, -20.0)        # looking north over the left half
    sel = simple_select([(tree(), np.eye(4))], p, cfg, resident=frozenset({(0, 0)}))
    assert list(sel.draw_node) == [0]
    assert 1 in sel.load_node.tolist()


def test_budget_and_frustum():
    cfg = dict(defaults(), budget=500)
    sel = simple_select([(tree(), np.eye(4))], pose([25, -30, 20], 0.0, -20.0), cfg, frozenset())
    assert sel.load_node.tolist() == [0] and sel.points_selected == 100        # leaves do not fit
    behind = simple_select([(tree(), np.eye(4))], pose([50, -30, 20], 180.0, 0.0), defaults(), frozenset())
    assert len(behind.draw_node) == 0 and len(behind.load_node) == 0
