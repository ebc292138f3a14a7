"""The panda-gym (PyBullet) adapter: every call hr makes to PyBullet itself, in one module.

panda-gym's own API (``robot.set_action``, ``sim.step``, ``robot.get_ee_position``, ``task.reset``) runs the
PandaReach and PandaPush tasks (:mod:`hr.envs`, :mod:`hr.push`, :mod:`hr.contact`); what panda-gym does not
offer goes to its PyBullet client here, and nowhere else (``grep -rn physics_client src/hr`` lists this file):

- :class:`CachingClient` / :func:`fast_client`: the client with its bound functions kept (the same calls);
- :func:`place`: teleport's arm placement, PyBullet's inverse kinematics at panda-gym's end-effector
  orientation (:data:`EE_ORIENTATION`, :data:`IK_ITERATIONS`, :data:`IK_THRESHOLD`);
- :func:`teleport`: section 9's teleport, the arm and PandaPush's cube, or a counted fallback;
- :func:`renew_object`: PandaPush's cube made again, without contact history;
- :func:`joint_targets` / :func:`set_arm_state`: PandaReach under joint control (:mod:`hr.joints`): the joint angles
  that put the end effector at a position (IK from panda-gym's neutral pose), and the arm's joint angles and
  velocities written exactly.

The MuJoCo side is :mod:`hr.fetch`; :mod:`hr.tasks` puts both behind one :class:`hr.tasks.Task`.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import inspect
import os
import sys
from typing import Iterator

import gymnasium as gym
import numpy as np

IK_ITERATIONS, IK_THRESHOLD = 100, 1e-6
EE_ORIENTATION = np.array([1.0, 0.0, 0.0, 0.0])  # panda-gym's end-effector control keeps this orientation


@contextlib.contextmanager
def quiet_native_output() -> Iterator[None]:
    """Silence what PyBullet's C code prints on import and connect (it would land in notebook outputs)."""
    libc = ctypes.CDLL(None)
    sys.stdout.flush()
    sys.stderr.flush()
    libc.fflush(None)
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in saved:
            os.dup2(devnull, fd)
        yield
    finally:
        libc.fflush(None)
        for fd, copy in saved.items():
            os.dup2(copy, fd)
            os.close(copy)
        os.close(devnull)


with quiet_native_output():
    import panda_gym  # noqa: F401  (registers PandaReach-v3; imported here so spawned workers see it)
    import pybullet
    from pybullet_utils.bullet_client import BulletClient


class CachingClient(BulletClient):
    """pybullet_utils' client, with each PyBullet function it hands out kept once made.

    ``BulletClient.__getattr__`` builds a new ``functools.partial`` (after an ``inspect.isbuiltin`` check) on
    every attribute read, and panda-gym reads one per PyBullet call: about 33 a PandaReach step, 20 of them
    ``stepSimulation``. Keeping the partial (the same function, the same client id) makes the same calls
    with the same arguments, so every number is unchanged; ``env.step`` measured 1.02-1.06x faster here
    (1.45 against 1.38 ms, 3,000 steps, alternated). ``disconnect`` is never kept: reading it marks the
    client closed, as in the parent."""

    def __getattr__(self, name):
        attribute = getattr(pybullet, name)
        if inspect.isbuiltin(attribute):
            attribute = functools.partial(attribute, physicsClientId=self._client)
        if name == "disconnect":
            self._client = -1
        else:
            self.__dict__[name] = attribute
        return attribute


def fast_client(env: gym.Env) -> gym.Env:
    """``env`` with its PyBullet client switched to :class:`CachingClient` (in place; returned for chaining)."""
    sim = env.unwrapped.sim
    if type(sim.physics_client) is BulletClient:
        sim.physics_client.__class__ = CachingClient
    return env


def place(robot, sim, position: np.ndarray, iterations: int = IK_ITERATIONS, threshold: float = IK_THRESHOLD
          ) -> float:
    """Move the arm so that its end effector is at ``position`` (IK, joints reset, velocities zero);
    returns the placement error in metres."""
    angles = sim.physics_client.calculateInverseKinematics(
        bodyUniqueId=sim._bodies_idx[robot.body_name], endEffectorLinkIndex=robot.ee_link,
        targetPosition=np.asarray(position, dtype=float), targetOrientation=EE_ORIENTATION,
        maxNumIterations=iterations, residualThreshold=threshold)
    robot.set_joint_angles(np.asarray(angles))
    return float(np.linalg.norm(robot.get_ee_position() - np.asarray(position)))


def joint_targets(robot, sim, position: np.ndarray, iterations: int = IK_ITERATIONS,
                  threshold: float = IK_THRESHOLD) -> np.ndarray:
    """The 7 arm joint angles (float64) that put the end effector at ``position`` at panda-gym's end-effector
    orientation: PyBullet's IK solved from panda-gym's neutral pose (the arm is left there), so that the answer
    depends on the position alone."""
    robot.set_joint_neutral()
    angles = sim.physics_client.calculateInverseKinematics(
        bodyUniqueId=sim._bodies_idx[robot.body_name], endEffectorLinkIndex=robot.ee_link,
        targetPosition=np.asarray(position, dtype=float), targetOrientation=EE_ORIENTATION,
        maxNumIterations=iterations, residualThreshold=threshold)
    return np.asarray(angles[:7], dtype=np.float64)


def set_arm_state(robot, sim, angles: np.ndarray, velocities: np.ndarray | None = None) -> None:
    """Write the 7 arm joints' angles and (else zero) velocities exactly; the fingers are left as they are."""
    pc, body = sim.physics_client, sim._bodies_idx[robot.body_name]
    v = np.zeros(7) if velocities is None else np.asarray(velocities, dtype=float)
    for j, (q, w) in enumerate(zip(np.asarray(angles, dtype=float), v)):
        pc.resetJointState(body, j, float(q), float(w))


def teleport(u, positions: np.ndarray, with_cube: bool, tolerance: float, rest_height: float, penetration: float,
             separations: int) -> dict:
    """Place the arm (IK) and, ``with_cube`` (PandaPush), the cube (on the table at ``rest_height``, at rest, its orientation kept)
    at the imagined state, or fall back: where the arm would land farther than ``tolerance`` from the imagined
    end effector, or the cube would sit more than ``penetration`` inside the arm, the simulator is left as
    it was (the real step then continues from its own state, as reset sync does) and ``fallback`` says so.
    Returns the arm's distance from the imagined end effector after IK, how far the cube jumped, how far an
    imagined cube inside the table was lifted onto it or one above it lowered onto it (m), and ``fallback``."""
    robot, sim = u.robot, u.sim
    pc, arm_body = sim.physics_client, sim._bodies_idx[robot.body_name]
    joints = list(robot.joint_indices)
    saved = [pc.getJointState(arm_body, j)[:2] for j in joints]
    arm_error = place(robot, sim, positions[:3])
    out = {"arm_error_m": arm_error, "cube_jump_m": 0.0, "cube_lifted_m": 0.0, "cube_lowered_m": 0.0,
           "cube_separated_m": 0.0, "fallback": ""}

    def restore_arm():
        for j, (q, v) in zip(joints, saved):
            pc.resetJointState(arm_body, j, q, v)

    if arm_error > tolerance:
        restore_arm()
        out["fallback"] = "arm beyond tolerance"
        return out
    if with_cube:
        body = sim._bodies_idx["object"]
        before, orientation = pc.getBasePositionAndOrientation(body)
        velocity = pc.getBaseVelocity(body)
        cube = np.array(positions[3:6], dtype=float)
        out["cube_lifted_m"] = float(max(0.0, rest_height - cube[2]))
        out["cube_lowered_m"] = float(max(0.0, cube[2] - rest_height))
        cube[2] = rest_height  # on the table: never inside it, never floating above it (counted above)
        pc.resetBasePositionAndOrientation(body, cube, orientation)
        pc.resetBaseVelocity(body, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        moved = 0.0
        for _ in range(separations):  # an imagined cube inside the fingers: pushed out along the contact normal
            points = pc.getClosestPoints(arm_body, body, 0.0)
            deepest = min(points, key=lambda c: c[8], default=None)
            if deepest is None or deepest[8] >= -penetration:
                break
            normal = np.array(deepest[7][:2], dtype=float)  # on the cube, from the cube toward the arm
            if np.linalg.norm(normal) < 1e-6:
                break
            shift = normal / np.linalg.norm(normal) * deepest[8]  # away from the arm by the depth
            cube[:2] += shift
            moved += float(np.linalg.norm(shift))
            pc.resetBasePositionAndOrientation(body, cube, orientation)
        out["cube_separated_m"] = moved
        out["cube_jump_m"] = float(np.linalg.norm(cube - np.asarray(before)))
        deepest = min((c[8] for c in pc.getClosestPoints(arm_body, body, 0.0)), default=0.0)
        if deepest < -penetration:
            pc.resetBasePositionAndOrientation(body, before, orientation)
            pc.resetBaseVelocity(body, *velocity)
            restore_arm()
            out["fallback"] = "cube inside the arm"
    return out


def renew_object(u) -> None:
    """Remove PandaPush's cube and create it again (same shape, mass and colour as panda-gym's scene): a body
    with no contact manifolds (:class:`hr.push.FreshContacts`)."""
    sim = u.sim
    sim.physics_client.removeBody(sim._bodies_idx.pop("object"))
    size = u.task.object_size
    sim.create_box(body_name="object", half_extents=np.ones(3) * size / 2, mass=1.0,
                   position=np.array([0.0, 0.0, size / 2]), rgba_color=np.array([0.1, 0.9, 0.1, 1.0]))
