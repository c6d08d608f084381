import socket

import numpy as np
import pytest
import yourdfpy

from gaafdex_core.errors import InputError
from gaafdex_core.hand import (
    ACTUATED_JOINTS,
    DEFAULT_URDF,
    FINGERS,
    TIP_LINKS,
    InspireHand,
    default_gestures,
    from_controller,
    load_gestures,
    load_hand,
    open_hand,
    to_controller,
)
from gaafdex_core.taxonomy import PAIR_GESTURE


def random_actuated(hand, rng):
    return {n: float(rng.uniform(*hand.limits(n))) for n in ACTUATED_JOINTS}


def test_fk_matches_reference_urdf(shared):
    """Our URDF, through our FK, against the real hand's URDF through yourdfpy."""
    ref = yourdfpy.URDF.load(str(shared / "reference/inspire_hand/inspire_hand_right.urdf"),
                             load_meshes=False, build_scene_graph=True)
    hand = load_hand()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(250):
        q = random_actuated(hand, rng)
        ref.update_cfg(q)
        ours = hand.tip_poses(q)
        for finger, link in TIP_LINKS.items():
            want = ref.get_transform(link, "R_hand_base_link")[:3, 3]
            worst = max(worst, float(np.linalg.norm(ours[finger][:3, 3] - want)))
    assert worst < 1e-3


def test_our_fk_agrees_with_yourdfpy_on_every_link():
    hand = load_hand()
    ref = yourdfpy.URDF.load(str(DEFAULT_URDF), load_meshes=False, build_scene_graph=True)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = random_actuated(hand, rng)
        ref.update_cfg(q)
        poses = hand.link_poses(q)
        for link in hand.links:
            assert np.allclose(poses[link], ref.get_transform(link, "R_hand_base_link"),
                               atol=1e-9)


def test_limits_mimic_and_geometry_are_primitives():
    hand = load_hand()
    assert hand.limits("R_thumb_proximal_yaw_joint") == (-0.1, 1.3)
    assert hand.limits("R_thumb_proximal_pitch_joint") == (0.0, 0.5)
    assert all(hand.limits(f"R_{f}_proximal_joint") == (0.0, 1.7)
               for f in ("index", "middle", "ring", "pinky"))
    full = hand.full_configuration(dict(open_hand(), R_thumb_proximal_pitch_joint=0.5,
                                        R_ring_proximal_joint=1.2))
    assert full["R_thumb_intermediate_joint"] == pytest.approx(0.8)
    assert full["R_thumb_distal_joint"] == pytest.approx(1.2)
    assert full["R_ring_intermediate_joint"] == pytest.approx(1.2)
    kinds = {v.kind for v in hand.visuals()}
    assert kinds <= {"box", "cylinder", "sphere"} and "mesh" not in kinds
    # fingers point along -y from knuckles ~0.137 m from the root
    tips = hand.tip_poses(open_hand())
    assert all(tips[f][1, 3] < -0.17 for f in ("index", "middle", "ring", "pinky"))
    assert tips["index"][2, 3] < tips["pinky"][2, 3]


def test_out_of_limit_joint_is_refused():
    hand = load_hand()
    with pytest.raises(InputError, match=r"R_index_proximal_joint.*limits 0…1\.7"):
        hand.check_actuated(dict(open_hand(), R_index_proximal_joint=2.0))
    with pytest.raises(InputError, match=r"R_pinky_proximal_joint.*missing"):
        hand.check_actuated({n: 0.0 for n in ACTUATED_JOINTS[:-1]})


def test_controller_units():
    hand = load_hand()
    lower = {n: hand.limits(n)[0] for n in ACTUATED_JOINTS}
    upper = {n: hand.limits(n)[1] for n in ACTUATED_JOINTS}
    assert to_controller(hand, lower) == [1000] * 6
    assert to_controller(hand, upper) == [0] * 6
    q = dict(lower, R_index_proximal_joint=0.85, R_thumb_proximal_yaw_joint=0.6)
    values = to_controller(hand, q)
    assert values[3] == 500 and values[5] == 500  # index is 4th, thumb rotation 6th
    back = from_controller(hand, values)
    assert list(back) == list(ACTUATED_JOINTS)
    assert all(abs(back[n] - q[n]) < 2e-3 for n in ACTUATED_JOINTS)
    with pytest.raises(InputError, match=r"controller\.little"):
        from_controller(hand, [1200, 0, 0, 0, 0, 0])


def test_urdf_missing_a_joint_is_refused(tmp_path):
    text = DEFAULT_URDF.read_text()
    start = text.index('<joint name="R_ring_proximal_joint"')
    end = text.index("</joint>", start) + len("</joint>")
    bad = tmp_path / "bad.urdf"
    bad.write_text(text[:start] + text[end:])
    with pytest.raises(InputError, match=r"bad.urdf: field 'joint R_ring_proximal_joint'"):
        InspireHand(bad)
    (tmp_path / "junk.urdf").write_text("<robot name='x'><link name=")
    with pytest.raises(InputError, match="well-formed XML"):
        InspireHand(tmp_path / "junk.urdf")


def test_reference_urdf_loads_as_a_hand(shared):
    hand = InspireHand(shared / "reference/inspire_hand/inspire_hand_right.urdf")
    assert any(v.kind == "mesh" for v in hand.visuals())


# ---------------------------------------------------------------------------- gestures


def tips(gesture):
    return {f: T[:3, 3] for f, T in load_hand().tip_poses(gesture.joints).items()}


def test_catalogue_is_complete_and_in_limits():
    gestures = default_gestures()
    assert sorted(gestures) == list(range(14))
    assert len({g.name for g in gestures.values()}) == 14
    hand = load_hand()
    for g in gestures.values():
        assert g.functional_finger in FINGERS and g.description
        hand.check_actuated(g.joints, tolerance=0.0)
    for gid in PAIR_GESTURE.values():
        assert gestures[gid].pairs


def test_gestures_have_the_shapes_their_names_say():
    g = default_gestures()
    dist = lambda t, a, b: float(np.linalg.norm(t[a] - t[b]))  # noqa: E731
    pinch = tips(g[4])
    assert dist(pinch, "thumb", "index") < 0.02  # thumb meets index
    wrap = tips(g[6])
    assert dist(wrap, "thumb", "index") > 0.05  # room for a bottle
    point = tips(g[9])
    others = [point[f][1] for f in ("middle", "ring", "pinky")]
    assert point["index"][1] < min(others) - 0.08  # index reaches far past the curled others
    flat = tips(g[3])
    assert all(flat[f][1] < -0.18 for f in ("index", "middle", "ring", "pinky"))
    trigger = g[0].joints
    assert trigger["R_index_proximal_joint"] < trigger["R_middle_proximal_joint"] - 0.4


def test_gesture_file_errors(tmp_path):
    bad = tmp_path / "g.yaml"
    text = (DEFAULT_URDF.parent / "inspire_gestures.yaml").read_text()
    bad.write_text(text.replace("R_index_proximal_joint: 0.75", "R_index_proximal_joint: 3.0"))
    with pytest.raises(InputError, match=r"gestures\[0\]\.joint R_index_proximal_joint"):
        load_gestures(bad)
    bad.write_text("gestures: [{id: 0, name: a, description: b, functional_finger: index, "
                   "joints: {}}]")
    with pytest.raises(InputError, match="missing"):
        load_gestures(bad)


# ---------------------------------------------------------------------------- viser


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("which", ["ours", "reference"])
def test_urdf_loads_in_viser_urdf(which, request):
    import viser

    from gaafdex_app.hand_view import HandView, pose_matrix, wxyz_position

    if which == "ours":
        path = DEFAULT_URDF
    else:
        path = request.getfixturevalue("shared") / "reference/inspire_hand/inspire_hand_right.urdf"
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        view = HandView(server, load_hand(path), root="/hand")
        assert view._names == ACTUATED_JOINTS
        T = np.eye(4)
        T[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
        T[:3, 3] = [0.1, 0.2, 0.3]
        wxyz, pos = wxyz_position(T)
        assert np.allclose(pos, [0.1, 0.2, 0.3])
        assert np.allclose(wxyz, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])
        assert np.allclose(pose_matrix(wxyz, pos), T)
        view.set_joints(default_gestures()[9].joints)
        # ViserUrdf posed its joint frames: the index tip frame sits where our FK puts it
        urdf = view.urdf._urdf
        want = load_hand().tip_poses(default_gestures()[9].joints)["index"][:3, 3]
        got = urdf.get_transform("R_index_tip", "R_hand_base_link")[:3, 3]
        assert np.linalg.norm(got - want) < 1e-3
        with pytest.raises(InputError):
            view.set_joints(dict(default_gestures()[9].joints, R_index_proximal_joint=9.0))
    finally:
        server.stop()


def test_cached_forward_kinematics_hands_out_copies_and_follows_the_joints():
    hand = load_hand()
    rng = np.random.default_rng(5)
    q = random_actuated(hand, rng)
    first = hand.link_poses(q)
    first["R_index_tip"][:3, 3] += 1.0  # a caller's change stays the caller's
    again = hand.link_poses(q)
    assert np.allclose(again["R_index_tip"][:3, 3], first["R_index_tip"][:3, 3] - 1.0)
    assert np.allclose(again["R_index_tip"], hand._forward(q)["R_index_tip"])
    for _ in range(70):  # more configurations than the cache keeps
        other = random_actuated(hand, rng)
        assert np.allclose(hand.link_poses(other)["R_thumb_tip"],
                           hand._forward(other)["R_thumb_tip"])
    assert len(hand._poses) == 64
