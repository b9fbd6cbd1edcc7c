"""The picking world: the xArm6 with its gripper and a synthetic tree as collision bodies, in
PyBullet (DIRECT mode: no window, deterministic).

Frames: ``base`` is the arm's base (REP-105: x forward, y left, z up), the arm's fixed base at
its origin; the stereo camera is fixed on the base (eye-to-hand) at :data:`BASE_FROM_CAMERA`,
looking along base +x. A :class:`~fruitloc.synth.StereoScene` is sampled in the left camera's
optical frame and moved into the base frame with :func:`scene_in_base`.

Bodies: apples are spheres, branches capsules, leaves boxes 2 mm thick with the leaf's
semi-axes (the ellipse's bounding rectangle: a little larger than the leaf). The arm's links
collide through their shipped meshes (PyBullet uses their convex hulls).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitloc.camera._transform import quaternion_from_rotation
from fruitloc.errors import expect
from fruitloc.synth import StereoScene, moved_scene

ARM_URDF = "xarm/xarm6_with_gripper.urdf"   # in pybullet_data
ARM_JOINTS = (1, 2, 3, 4, 5, 6)             # joint1..joint6 of the URDF
FINGER_JOINTS = (8, 9, 10, 11, 12, 13)      # the gripper's mimic joints, driven together
FLANGE_LINK = 6                             # link6: the tool flange, +z out of the flange
FINGER_OPEN_RAD = 0.0                       # the URDF's drive_joint lower limit (closed: 0.85)
# The grasp point (TCP) on the flange's z axis, at the middle of the finger pads: measured on
# the URDF, the pads span 0.105-0.177 m from the flange (closed fingers' AABB); the fingers
# close along the flange's y.
TCP_OFFSET_M = 0.145
# The camera on a mast behind the arm's shoulder, level, looking forward (base +x).
CAMERA_POSITION_IN_BASE_M = (-0.10, 0.0, 0.45)
# Optical axes in the base frame: x_cam = -y_base (right), y_cam = -z_base (down), z_cam = +x.
BASE_FROM_CAMERA_ROTATION = np.array([[0.0, 0.0, 1.0],
                                      [-1.0, 0.0, 0.0],
                                      [0.0, -1.0, 0.0]])
LEAF_THICKNESS_M = 0.002


def _base_from_camera() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = BASE_FROM_CAMERA_ROTATION
    T[:3, 3] = CAMERA_POSITION_IN_BASE_M
    return T


#: 4x4 pose of the left camera's optical frame in the base frame (the default mount)
BASE_FROM_CAMERA = _base_from_camera()
# Home: the arm folded up and turned to its left (joint1 +90 deg), the gripper out of the
# tree and the camera's view (every sampled occluder is >= 0.25 m in front of the camera, so
# at base x >= 0.15 m; the folded arm stays within |x| < 0.1 m).
HOME_Q_RAD = (np.pi / 2, -0.95, -0.75, 0.0, 0.15, 0.0)
# Where the arm serves the tree best with the gripper level, measured with solve_ik over the
# camera's view: apple centres 0.55-0.8 m from the camera (base x 0.45-0.7 m); nearer the TCP
# cannot stay level in front of the shoulder, farther the corners fall out of reach.
REACHABLE_DISTANCE_RANGE_M = (0.55, 0.8)
# Seeds for the inverse kinematics, tried in turn: elbow up, wrist down to level (measured to
# reach the band above from at least one of them).
IK_SEEDS_RAD = ((0.0, -0.5, -0.8, 0.0, 1.3, 0.0), (0.0, 0.0, -1.0, 0.0, 1.0, 0.0),
                (0.0, 0.3, -1.5, 0.0, 1.2, 0.0), (0.0, -0.9, -0.3, 0.0, 1.2, 0.0))


def pybullet_module():
    """The ``pybullet`` module (imported here so that ``import fruitloc`` stays light)."""
    try:
        import pybullet
        import pybullet_data  # noqa: F401  (shipped with the wheel)
    except ImportError:
        from fruitloc.errors import ModelError

        raise ModelError("the picking simulation needs PyBullet: pip install "
                         "'fruitloc[sim]' (pybullet==3.2.7)") from None
    return pybullet


def scene_in_base(scene: StereoScene, base_from_camera: np.ndarray = BASE_FROM_CAMERA
                  ) -> StereoScene:
    """``scene`` (left camera frame) with every object in the base frame."""
    T = np.asarray(base_from_camera, dtype=float)
    expect(T.shape == (4, 4) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6),
           "base_from_camera as a 4x4 rigid transform", getattr(T, "shape", T))
    # moved_scene applies "camera_from_base" to base-frame objects: the same map, any frames
    return moved_scene(scene, T)


def frame_with_z(z: np.ndarray, hint: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit ``z`` and whose first column lies in the
    plane of ``z`` and ``hint`` (any other direction where they are parallel)."""
    z = z / np.linalg.norm(z)
    x = hint - (hint @ z) * z
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        x = x - (x @ z) * z
    x = x / np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class Obstacle:
    """One collision body of the tree: ``kind`` ``apple`` / ``branch`` / ``leaf`` and its
    index in the scene's tuple of that kind."""

    body: int
    kind: str
    index: int


class PickingWorld:
    """A PyBullet world (DIRECT mode) holding the arm; :meth:`place` puts a tree in it.

    The arm is loaded once (0.3 s) and the tree's bodies are replaced per trial. Use as a
    context manager, or call :meth:`close`.

    >>> with PickingWorld() as world:                     # doctest: +SKIP
    ...     world.place(scene_in_base(scene))
    ...     world.hard_contacts(HOME_Q_RAD)
    []
    """

    def __init__(self) -> None:
        p = pybullet_module()
        import pybullet_data

        self._p = p
        self.client = p.connect(p.DIRECT)
        p.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=self.client)
        self.robot = p.loadURDF(ARM_URDF, useFixedBase=True, physicsClientId=self.client)
        info = [p.getJointInfo(self.robot, j, physicsClientId=self.client) for j in ARM_JOINTS]
        self.lower_rad = np.array([i[8] for i in info])
        self.upper_rad = np.array([i[9] for i in info])
        self.obstacles: list[Obstacle] = []
        self.scene: StereoScene | None = None
        self.set_fingers(FINGER_OPEN_RAD)
        self.set_q(HOME_Q_RAD)

    # ------------------------------------------------------------------ lifetime
    def close(self) -> None:
        if self.client is not None and self._p.isConnected(self.client):
            self._p.disconnect(self.client)
        self.client = None

    def __enter__(self) -> PickingWorld:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ the tree
    def place(self, scene_base: StereoScene) -> None:
        """Replace the tree by ``scene_base``'s apples, branches and leaves (base frame)."""
        p, c = self._p, self.client
        for o in self.obstacles:
            p.removeBody(o.body, physicsClientId=c)
        self.obstacles = []
        self.scene = scene_base
        for i, a in enumerate(scene_base.apples):
            shape = p.createCollisionShape(p.GEOM_SPHERE, radius=float(a.radius_m),
                                           physicsClientId=c)
            self._add(shape, a.center_m, np.eye(3), "apple", i)
        for i, b in enumerate(scene_base.branches):
            axis = b.end_m - b.start_m
            shape = p.createCollisionShape(p.GEOM_CAPSULE, radius=float(b.radius_m),
                                           height=float(np.linalg.norm(axis)), physicsClientId=c)
            self._add(shape, (b.start_m + b.end_m) / 2, frame_with_z(axis, np.array([1.0, 0, 0])),
                      "branch", i)
        for i, lf in enumerate(scene_base.leaves):
            half = [float(lf.semi_axes_m[0]), float(lf.semi_axes_m[1]), LEAF_THICKNESS_M / 2]
            shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
            self._add(shape, lf.center_m, frame_with_z(lf.normal, lf.major_axis), "leaf", i)

    def _add(self, shape: int, position_m, rotation, kind: str, index: int) -> None:
        body = self._p.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                       basePosition=[float(v) for v in position_m],
                                       baseOrientation=quaternion_from_rotation(rotation).tolist(),
                                       physicsClientId=self.client)
        self.obstacles.append(Obstacle(body, kind, index))

    def body_pose(self, obstacle: Obstacle) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3, 3)) of ``obstacle`` in the base frame."""
        pos, quat = self._p.getBasePositionAndOrientation(obstacle.body,
                                                          physicsClientId=self.client)
        R = np.array(self._p.getMatrixFromQuaternion(quat)).reshape(3, 3)
        return np.array(pos), R

    def hard_obstacles(self) -> list[Obstacle]:
        """Branches and apples (a leaf bends out of the way: soft)."""
        return [o for o in self.obstacles if o.kind != "leaf"]

    def aabb_m(self, obstacle: Obstacle) -> tuple[np.ndarray, np.ndarray]:
        """The (lower, upper) corners of ``obstacle``'s axis-aligned box in the base frame."""
        lo, hi = self._p.getAABB(obstacle.body, physicsClientId=self.client)
        return np.array(lo), np.array(hi)

    def obstacle(self, kind: str, index: int) -> Obstacle:
        return next(o for o in self.obstacles if o.kind == kind and o.index == index)

    # ------------------------------------------------------------------ the arm
    def set_q(self, q_rad) -> None:
        """Put the six arm joints at ``q_rad`` (kinematics only, no dynamics)."""
        for j, v in zip(ARM_JOINTS, q_rad):
            self._p.resetJointState(self.robot, j, float(v), physicsClientId=self.client)

    def set_fingers(self, angle_rad: float) -> None:
        for j in FINGER_JOINTS:
            self._p.resetJointState(self.robot, j, float(angle_rad), physicsClientId=self.client)

    def tcp_pose(self, q_rad) -> tuple[np.ndarray, np.ndarray]:
        """(TCP position (3,), flange rotation (3, 3)) in the base frame at ``q_rad``; the
        rotation's z is the approach axis, its y the fingers' closing direction."""
        self.set_q(q_rad)
        state = self._p.getLinkState(self.robot, FLANGE_LINK, computeForwardKinematics=True,
                                     physicsClientId=self.client)
        R = np.array(self._p.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]) + TCP_OFFSET_M * R[:, 2], R

    def solve_ik(self, tcp_m: np.ndarray, rotation: np.ndarray, seed_q_rad,
                 *, position_tol_m: float = 0.002, angle_tol_rad: float = np.deg2rad(3.0),
                 iterations: int = 6) -> np.ndarray | None:
        """Joint angles that put the TCP at ``tcp_m`` with the flange at ``rotation`` (base
        frame), refined from ``seed_q_rad``; None where none is found within the tolerances
        and the joint limits (PyBullet's damped least squares, re-seeded with its own answer)."""
        p, c = self._p, self.client
        flange_m = tcp_m - TCP_OFFSET_M * rotation[:, 2]
        quat = quaternion_from_rotation(rotation).tolist()
        q = np.array(seed_q_rad, dtype=float)
        for _ in range(iterations):
            self.set_q(q)
            sol = p.calculateInverseKinematics(self.robot, FLANGE_LINK, flange_m.tolist(), quat,
                                               maxNumIterations=100, residualThreshold=1e-5,
                                               physicsClientId=c)
            q = np.array(sol[:6])
            # joints 1, 4, 6 turn +-2 pi: take the turn nearest the seed
            q = np.asarray(seed_q_rad) + np.angle(np.exp(1j * (q - np.asarray(seed_q_rad))))
            if self._within(q, tcp_m, rotation, position_tol_m, angle_tol_rad):
                return q
        return None

    def _within(self, q, tcp_m, rotation, position_tol_m, angle_tol_rad) -> bool:
        if np.any(q < self.lower_rad) or np.any(q > self.upper_rad):
            return False
        tcp, R = self.tcp_pose(q)
        cos = np.clip((np.trace(R.T @ rotation) - 1) / 2, -1.0, 1.0)
        return bool(np.linalg.norm(tcp - tcp_m) <= position_tol_m
                    and np.arccos(cos) <= angle_tol_rad)

    # ------------------------------------------------------------------ collision queries
    def clearance_m(self, q_rad, obstacles: list[Obstacle], influence_m: float) -> float:
        """Smallest distance between the arm (every link, gripper included) and
        ``obstacles`` at ``q_rad``; ``influence_m`` when nothing is nearer (negative:
        penetration)."""
        self.set_q(q_rad)
        best = influence_m
        for o in obstacles:
            for pt in self._p.getClosestPoints(self.robot, o.body, influence_m,
                                               physicsClientId=self.client):
                best = min(best, pt[8])
        return best

    def touching(self, q_rad, obstacles: list[Obstacle], margin_m: float = 0.0
                 ) -> list[Obstacle]:
        """The obstacles within ``margin_m`` of the arm at ``q_rad`` (0: in contact)."""
        self.set_q(q_rad)
        return [o for o in obstacles
                if any(pt[8] <= margin_m for pt in self._p.getClosestPoints(
                    self.robot, o.body, max(margin_m, 0.0) + 1e-4, physicsClientId=self.client))]


__all__ = ["ARM_URDF", "BASE_FROM_CAMERA", "FINGER_OPEN_RAD", "HOME_Q_RAD",
           "Obstacle", "PickingWorld", "TCP_OFFSET_M", "frame_with_z",
           "pybullet_module", "scene_in_base"]
