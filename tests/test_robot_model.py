"""The URDF and the analytic kinematics agree with robot_spec and with PyBullet."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from nao_reach_env import kinematics as kin
from nao_reach_env import robot_spec as spec
from nao_reach_env.urdf import URDF_PATH, build_urdf, capsule_pose

# PyBullet's client API hands link poses over in single precision: a coordinate near 0.2 m is
# only resolved to ~1.5e-8 m (float32 spacing), so 1e-9 m agreement with getLinkState cannot
# be had. We hold the analytic model to 1e-12 m against an independent double-precision chain
# built from the URDF file, and to 5e-8 m against PyBullet's link states.
PYBULLET_TOL_M = 5e-8


@pytest.fixture(scope="module")
def urdf_tree() -> ET.Element:
    return ET.parse(URDF_PATH).getroot()


def _floats(text: str) -> np.ndarray:
    return np.array([float(v) for v in text.split()])


def test_committed_urdf_is_generated_from_spec():
    assert URDF_PATH.read_text() == build_urdf()


def test_urdf_joints_match_spec(urdf_tree):
    joints = {j.get("name"): j for j in urdf_tree.findall("joint")}
    for js in spec.JOINTS:
        j = joints[js.name]
        assert j.get("type") == "revolute"
        assert j.find("parent").get("link") == js.parent and j.find("child").get("link") == js.child
        np.testing.assert_array_equal(_floats(j.find("origin").get("xyz")), js.origin_m)
        np.testing.assert_array_equal(_floats(j.find("axis").get("xyz")), js.axis)
        limit = j.find("limit")
        assert float(limit.get("lower")) == js.lower_rad and float(limit.get("upper")) == js.upper_rad
        assert float(limit.get("velocity")) == js.max_speed_rad_s and float(limit.get("effort")) == js.max_torque_nm
    assert joints["RWristYaw"].get("type") == "fixed"
    np.testing.assert_array_equal(_floats(joints["RWristYaw"].find("origin").get("xyz")), spec.WRIST_ORIGIN_M)
    np.testing.assert_array_equal(_floats(joints["RHand"].find("origin").get("xyz")), spec.HAND_OFFSET_M)


def test_urdf_inertials_and_shapes_match_spec(urdf_tree):
    links = {link.get("name"): link for link in urdf_tree.findall("link")}
    for inertial in spec.INERTIALS:
        node = links[inertial.link].find("inertial")
        assert float(node.find("mass").get("value")) == inertial.mass_kg
        np.testing.assert_array_equal(_floats(node.find("origin").get("xyz")), inertial.com_m)
        i = node.find("inertia")
        got = [float(i.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")]
        assert got == list(inertial.inertia_kg_m2)
    for capsule in spec.LINK_CAPSULES:
        geom = links[capsule.link].find("collision/geometry/capsule")
        centre, rpy, length = capsule_pose(capsule)
        assert float(geom.get("radius")) == capsule.radius_m
        assert float(geom.get("length")) == pytest.approx(length, abs=1e-15)
        # The capsule's axis (local z) runs along the documented segment.
        axis = Rotation.from_euler("xyz", rpy).apply([0.0, 0.0, 1.0])
        seg = np.subtract(capsule.end_m, capsule.start_m)
        np.testing.assert_allclose(axis, seg / np.linalg.norm(seg), atol=1e-12)
    box = _floats(links["torso"].find("collision/geometry/box").get("size"))
    np.testing.assert_array_equal(box, 2 * np.asarray(spec.TORSO_HALF_EXTENTS_M))


def _urdf_chain_hand(tree: ET.Element, q: np.ndarray) -> np.ndarray:
    """Hand position by composing the URDF's joint transforms (independent of kinematics.py)."""
    joints = {j.find("child").get("link"): j for j in tree.findall("joint")}
    chain, link = [], "RHand"
    while link in joints:
        chain.append(joints[link])
        link = joints[link].find("parent").get("link")
    names = list(spec.JOINT_NAMES)
    transform = np.eye(4)
    for joint in reversed(chain):
        step = np.eye(4)
        step[:3, 3] = _floats(joint.find("origin").get("xyz"))
        if joint.get("type") == "revolute":
            angle = q[names.index(joint.get("name"))]
            step[:3, :3] = Rotation.from_rotvec(angle * _floats(joint.find("axis").get("xyz"))).as_matrix()
        transform = transform @ step
    return transform[:3, 3]


def test_kinematics_matches_urdf_chain_in_double_precision(urdf_tree):
    rng = np.random.default_rng(0)
    qs = rng.uniform(spec.LOWER_RAD, spec.UPPER_RAD, size=(200, 4))
    expected = np.array([_urdf_chain_hand(urdf_tree, q) for q in qs])
    np.testing.assert_allclose(kin.hand_position(qs), expected, atol=1e-12, rtol=0)


def test_documented_check_values():
    np.testing.assert_allclose(kin.hand_position(np.array([0, 0, 0, 0.0349])), [0.2186, -0.1090, 0.0879], atol=3e-4)
    np.testing.assert_allclose(kin.hand_position(np.array([1, 0.1, -0.4, 0.6])), [0.0743, -0.0389, -0.0827], atol=3e-4)


def test_kinematics_matches_pybullet_link_states():
    client = p.connect(p.DIRECT)
    try:
        robot = p.loadURDF(str(URDF_PATH), useFixedBase=True, physicsClientId=client)
        names = [p.getJointInfo(robot, i, physicsClientId=client)[12].decode()
                 for i in range(p.getNumJoints(robot, physicsClientId=client))]
        idx = {"elbow": names.index("RElbow"), "wrist": names.index("RWrist"), "hand": names.index("RHand")}
        rng = np.random.default_rng(1)
        qs = rng.uniform(spec.LOWER_RAD, spec.UPPER_RAD, size=(1000, 4))
        worst = 0.0
        for q in qs:
            for i in range(4):
                p.resetJointState(robot, i, q[i], physicsClientId=client)
            for name, link in idx.items():
                got = p.getLinkState(robot, link, computeForwardKinematics=1, physicsClientId=client)[4]
                err = np.abs(np.asarray(got) - kin.point_position(q, kin.ARM_POINTS[name])).max()
                worst = max(worst, err)
        assert worst < PYBULLET_TOL_M, worst
    finally:
        p.disconnect(client)


@pytest.mark.parametrize("point", list(kin.ARM_POINTS.values()), ids=list(kin.ARM_POINTS))
def test_derivatives_against_finite_differences(point):
    rng = np.random.default_rng(2)
    q = rng.uniform(spec.LOWER_RAD, spec.UPPER_RAD, size=(50, 4))
    pos, jac, hess = kin.point_derivatives(q, point)
    np.testing.assert_allclose(pos, kin.point_position(q, point), atol=1e-15)
    h = 1e-6
    eye = np.eye(4)
    jac_fd = np.stack([(kin.point_position(q + h * eye[k], point) - kin.point_position(q - h * eye[k], point)) / (2 * h)
                       for k in range(4)], axis=-1)
    np.testing.assert_allclose(jac, jac_fd, atol=1e-9)
    hess_fd = np.stack([(kin.point_jacobian(q + h * eye[k], point) - kin.point_jacobian(q - h * eye[k], point)) / (2 * h)
                        for k in range(4)], axis=-1)
    np.testing.assert_allclose(hess, hess_fd, atol=1e-8)
    # Joints after the point's frame do not move it.
    assert np.all(jac[..., point.frame + 1:] == 0.0)


angles = arrays(np.float64, st.tuples(st.integers(1, 3), st.integers(1, 3), st.just(4)),
                elements=st.floats(-3.0, 3.0, allow_nan=False))


@settings(max_examples=60, deadline=None)
@given(angles)
def test_vectorised_over_batches(q):
    pos, jac, hess = kin.point_derivatives(q)
    assert pos.shape == q.shape[:-1] + (3,) and jac.shape == q.shape[:-1] + (3, 4)
    assert hess.shape == q.shape[:-1] + (3, 4, 4)
    flat = q.reshape(-1, 4)
    for i, qi in enumerate(flat):
        np.testing.assert_allclose(pos.reshape(-1, 3)[i], kin.hand_position(qi), atol=1e-15)
    np.testing.assert_allclose(hess, np.swapaxes(hess, -1, -2), atol=1e-15)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (4,), elements=st.floats(-3.0, 3.0, allow_nan=False)))
def test_rigid_link_lengths(q):
    """Distances that the chain keeps rigid do not depend on the angles."""
    shoulder = np.asarray(spec.JOINTS[0].origin_m)
    elbow, wrist, hand = kin.elbow_position(q), kin.wrist_position(q), kin.hand_position(q)
    assert np.linalg.norm(elbow - shoulder) == pytest.approx(np.linalg.norm(spec.JOINTS[2].origin_m), abs=1e-12)
    assert np.linalg.norm(wrist - elbow) == pytest.approx(np.linalg.norm(spec.WRIST_ORIGIN_M), abs=1e-12)
    assert np.linalg.norm(hand - wrist) == pytest.approx(np.linalg.norm(spec.HAND_OFFSET_M), abs=1e-12)
    # The shoulder pitch axis is +y: the pitch never changes the hand's y coordinate alone.
    q2 = np.array(q, dtype=float)
    q2[0] += 0.3
    rel, rel2 = hand - shoulder, kin.hand_position(q2) - shoulder
    assert rel[1] == pytest.approx(rel2[1], abs=1e-12)


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros((2, 5)), np.zeros(())])
def test_bad_shape_is_rejected(bad):
    with pytest.raises(ValueError, match="shape"):
        kin.hand_position(bad)
