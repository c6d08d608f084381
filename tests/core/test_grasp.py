import cv2
import numpy as np
import pytest

from gaafdex_core.capture import import_capture
from gaafdex_core.errors import InputError
from gaafdex_core.geometry import project_points, transform_points
from gaafdex_core.grasp import ContactParams, propose_grasp, robust_contact
from gaafdex_core.hand import (
    FINGERS,
    TIP_LINKS,
    default_gestures,
    hand_orientation_from_surface,
    hand_parts,
    load_hand,
    solve_wrist_pose,
)
from gaafdex_core.proposal import GraspProposal


def gaussian_heat(shape, u, v, sigma):
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]]
    return np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * sigma**2)).astype(np.float32)


def hand_surface_camera(proposal, T=None):
    T = np.asarray(proposal.T_camera_hand) if T is None else T
    return np.concatenate([m.vertices for m in hand_parts(load_hand(), proposal.grasp.joints, T)])


def tip_in_frame(proposal, frame="world"):
    hand = load_hand()
    g = proposal.grasp
    T = np.asarray(g.T_world_hand if frame == "world" else proposal.T_camera_hand)
    return (T @ hand.link_poses(g.joints)[TIP_LINKS[g.functional_finger]])[:3, 3]


@pytest.mark.parametrize("name", ["blue_mug", "red_mug", "white_mug", "mustard"])
def test_contact_on_real_objects(shared, name):
    src = shared / "reference/rgbd/6dofgraspnet" / f"{name}.npz"
    cap = import_capture(src)
    obj = np.load(src)["smoothed_object_pc"].astype(np.float64)
    uv = np.round(project_points(obj, cap.intrinsics)).astype(int)
    ok = (uv[:, 0] >= 0) & (uv[:, 0] < cap.width) & (uv[:, 1] >= 0) & (uv[:, 1] < cap.height)
    heat = np.zeros((cap.height, cap.width), np.float32)
    heat[uv[ok, 1], uv[ok, 0]] = 1.0
    heat = cv2.GaussianBlur(heat, (0, 0), 6)
    heat /= heat.max()
    p = propose_grasp(cap, heat, "hold", gesture_id=6)
    c = np.asarray(p.grasp.contact_camera)
    assert np.min(np.linalg.norm(obj - c, axis=1)) < 0.005
    assert np.linalg.norm(tip_in_frame(p, "camera") - c) < 0.0005
    n = np.asarray(p.normal_camera)
    assert np.dot(n, c) < 0  # the normal faces the camera


def test_contact_ignores_background_behind_a_thin_edge(capture_factory):
    depth = np.full((120, 160), 1.5, np.float32)  # far wall
    depth[:, 80:84] = 0.5  # a thin handle, 4 px wide
    cap = capture_factory(width=160, height=120, depth=depth)
    heat = gaussian_heat(depth.shape, 84.5, 60, 4.0)  # centred just off the edge
    contact = robust_contact(cap, heat)
    assert 80 <= contact.pixel[0] <= 83
    assert contact.point_camera[2] == pytest.approx(0.5, abs=1e-6)
    assert len(contact.rejected_pixels) > len(contact.used_pixels)  # most heat was on the wall


def test_contact_ignores_flying_pixels(capture_factory):
    depth = np.full((120, 160), 0.8, np.float32)
    depth[60, 80] = depth[61, 81] = 0.3  # specks in front, at the heat peak
    cap = capture_factory(width=160, height=120, depth=depth)
    contact = robust_contact(cap, gaussian_heat(depth.shape, 80, 60, 5.0),
                             ContactParams(top_n=60))
    assert contact.point_camera[2] == pytest.approx(0.8, abs=1e-6)


def test_tilted_plane_normal(capture_factory):
    yy, xx = np.mgrid[0:120, 0:160].astype(np.float32)
    n_true = np.array([0.3, 0.0, -1.0]) / np.linalg.norm([0.3, 0.0, -1.0])
    # plane n·p = d: z = d / (n·ray) for each pixel ray
    cap0 = capture_factory(width=160, height=120)
    K = cap0.intrinsics
    rays = np.stack([(xx - K.cx) / K.fx, (yy - K.cy) / K.fy, np.ones_like(xx)], -1)
    z = (-0.7) / (rays @ n_true)
    cap = capture_factory(width=160, height=120, depth=z.astype(np.float32))
    contact = robust_contact(cap, gaussian_heat(z.shape, 70, 50, 4.0))
    assert np.dot(contact.normal_camera, n_true) > 0.999


@pytest.mark.parametrize("gid", range(14))
def test_wrist_puts_each_finger_on_the_contact(capture_factory, gid):
    T = np.eye(4)
    T[:3, :3] = [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    T[:3, 3] = [0.2, -0.5, 0.4]
    cap = capture_factory(width=160, height=120, depth=0.6, T_world_camera=T)
    heat = gaussian_heat((120, 160), 90, 50, 4.0)
    hand = load_hand()
    for finger in FINGERS:
        p = propose_grasp(cap, heat, "hold", gesture_id=gid, finger=finger)
        contact = np.asarray(p.grasp.contact_world)
        assert np.linalg.norm(tip_in_frame(p) - contact) < 5e-4
        camera = np.asarray(p.grasp.contact_camera)
        assert np.allclose(contact, transform_points(T, camera[None])[0])
        # the pressing direction of the finger points into the surface (within 80°)
        R = np.asarray(p.grasp.T_world_hand)[:3, :3]
        press = R @ hand.closing_direction(p.grasp.joints, finger)
        assert np.dot(press, np.asarray(p.normal_world)) <= -np.cos(np.radians(80)) + 1e-9
        assert p.grasp.joints == default_gestures()[gid].joints
        # and it goes no deeper behind the wall it touches than the plain rule would
        rule = hand_orientation_from_surface(
            hand, p.grasp.joints, finger, np.asarray(p.normal_camera),
            np.asarray(p.grasp.contact_camera) / np.linalg.norm(p.grasp.contact_camera))
        T_rule = solve_wrist_pose(hand, p.grasp.joints, finger, camera, rule)
        behind = [np.mean(np.clip(pts[:, 2] - 0.62, 0, 0.2)) for pts in (
            hand_surface_camera(p), hand_surface_camera(p, T_rule))]
        assert behind[0] <= behind[1] + 0.001


def test_rule_orientation_when_nothing_is_in_the_way(capture_factory):
    """On a point seen with nothing around it, the hand presses straight into the surface."""
    depth = np.full((120, 160), np.nan, np.float32)
    depth[55:66, 75:86] = 0.6  # a small patch in empty space
    cap = capture_factory(width=160, height=120, depth=depth)
    p = propose_grasp(cap, gaussian_heat((120, 160), 80, 60, 3.0), "press", gesture_id=9)
    press = np.asarray(p.T_camera_hand)[:3, :3] @ load_hand().closing_direction(p.grasp.joints,
                                                                                 "index")
    assert np.dot(press, np.asarray(p.normal_camera)) == pytest.approx(-1.0, abs=1e-6)


def test_hand_does_not_go_under_the_table(shared):
    """A knife lying on a real table (GraspNet capture, real depth): the pinch stays above."""
    from gaafdex_core.capture import import_capture as imp

    cap = imp(shared / "reference/rgbd/graspnet_scene")
    # the table itself, right of the objects: a flat patch
    heat = gaussian_heat((cap.height, cap.width), 1100, 600, 6.0)
    p = propose_grasp(cap, heat, "clamp", gesture_id=5)
    hand = load_hand()
    c = np.asarray(p.grasp.contact_camera)
    rule = hand_orientation_from_surface(hand, p.grasp.joints, "index", np.asarray(p.normal_camera),
                                         c / np.linalg.norm(c))
    T_rule = solve_wrist_pose(hand, p.grasp.joints, "index", c, rule)

    def hidden_mm(T):  # mean depth beyond 2 cm behind the observed surface
        pts = hand_surface_camera(p, T)
        K = cap.intrinsics
        u = np.round(K.fx * pts[:, 0] / pts[:, 2] + K.cx).astype(int)
        v = np.round(K.fy * pts[:, 1] / pts[:, 2] + K.cy).astype(int)
        ok = (u >= 0) & (u < cap.width) & (v >= 0) & (v < cap.height)
        behind = pts[ok, 2] - cap.depth_m[v[ok], u[ok]] - 0.02
        return 1000 * np.mean(np.clip(behind[np.isfinite(behind)], 0, 0.2))

    ours, plain = hidden_mm(np.asarray(p.T_camera_hand)), hidden_mm(T_rule)
    assert ours < 1.5 and ours < plain / 3


def test_given_orientation_is_kept(capture_factory):
    cap = capture_factory(width=160, height=120, depth=0.6, tool="drill")
    theta = 0.7
    R = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0],
                  [0, 0, 1]])
    p = propose_grasp(cap, gaussian_heat((120, 160), 80, 60, 3.0), "press", R_world_hand=R)
    assert p.grasp.gesture_id == 0 and p.grasp.functional_finger == "index"  # press drill → trigger
    assert np.allclose(np.asarray(p.grasp.T_world_hand)[:3, :3], R)
    assert np.linalg.norm(tip_in_frame(p) - np.asarray(p.grasp.contact_world)) < 5e-4


def test_proposal_json_round_trip(tmp_path, capture_factory):
    cap = capture_factory(width=160, height=120, depth=0.6, tool="kettle")
    p = propose_grasp(cap, gaussian_heat((120, 160), 80, 60, 3.0), "click")
    assert p.grasp.gesture_id == 9
    p.save(tmp_path / "p.json")
    back = GraspProposal.load(tmp_path / "p.json")
    assert back == p
    data = p.to_json()
    data["grasp"]["T_world_hand"] = [[1, 0], [0, 1]]
    with pytest.raises(InputError, match="T_world_hand"):
        GraspProposal.from_json(data, source="x.json")


def test_gesture_needs_a_tool_or_an_id(capture_factory):
    cap = capture_factory(width=160, height=120, depth=0.6)
    with pytest.raises(InputError, match="names no tool"):
        propose_grasp(cap, gaussian_heat((120, 160), 80, 60, 3.0), "hold")
    cap_kettle = capture_factory(width=160, height=120, depth=0.6, tool="kettle")
    with pytest.raises(InputError, match="not one of FAH's task–tool pairs"):
        propose_grasp(cap_kettle, gaussian_heat((120, 160), 80, 60, 3.0), "grip")
