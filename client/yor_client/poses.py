"""Rigid-body poses as 4x4 homogeneous matrices, and unit quaternions (w, x, y, z) -- the
robot's convention (MuJoCo's) -- for the client and the robot alike: one definition.

- :func:`pq_to_pose` / :func:`pose_to_pq`: (position, quaternion) <-> 4x4, the quaternion
  normalised on the way in and returned with w >= 0;
- :func:`quat_matrix`: the rotation of a (w, x, y, z) quaternion;
- batches of rotations (arrays of shape (..., 3) or (..., 4), numpy only): rotation vectors
  and quaternions (:func:`rotvec_quat`, :func:`quat_rotvec`, :func:`quat_mul`,
  :func:`quat_conj`), two columns of the matrix (:func:`rot6`), and the turn between two
  orientations (:func:`rotation_between`, :func:`rotate_by`) -- what ``yor_client.train``
  learns orientations with.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["pose_to_pq", "pq_to_pose", "quat_conj", "quat_matrix", "quat_mul", "quat_rotvec",
           "rot6", "rotate_by", "rotation_between", "rotvec_quat"]

FloatArray = npt.NDArray[np.float64]


def _unit(quat_wxyz: npt.ArrayLike) -> FloatArray:
    q = np.asarray(quat_wxyz, dtype=np.float64)
    n = float(np.linalg.norm(q))
    if q.shape != (4,) or not (math.isfinite(n) and n > 1e-9):
        raise ValueError(f"quaternion {q.tolist()} is not a (4,) vector with a direction")
    return q / n


def quat_matrix(quat_wxyz: npt.ArrayLike) -> FloatArray:
    """The 3x3 rotation of a (w, x, y, z) quaternion (normalised first)."""
    w, x, y, z = (float(v) for v in _unit(quat_wxyz))
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def pq_to_pose(pos: npt.ArrayLike, quat_wxyz: npt.ArrayLike) -> FloatArray:
    """A 4x4 from a position and a (w, x, y, z) quaternion (normalised here as the robot
    does)."""
    t = np.eye(4)
    t[:3, :3] = quat_matrix(quat_wxyz)
    t[:3, 3] = np.asarray(pos, dtype=np.float64)
    return t


def pose_to_pq(t: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """A 4x4's position and its rotation as a unit (w, x, y, z) quaternion, w >= 0."""
    m = np.asarray(t, dtype=np.float64)
    r = m[:3, :3]
    tr = float(np.trace(r))
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = np.array([0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s,
                      (r[1, 0] - r[0, 1]) / s])
    else:
        i = int(np.argmax(np.diag(r)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = math.sqrt(max(1.0 + r[i, i] - r[j, j] - r[k, k], 1e-12)) * 2.0
        q = np.empty(4)
        q[0] = (r[k, j] - r[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (r[j, i] + r[i, j]) / s
        q[1 + k] = (r[k, i] + r[i, k]) / s
    q /= np.linalg.norm(q)
    if q[0] < 0.0:
        q = -q
    return m[:3, 3].copy(), q


# -- batches of rotations ----------------------------------------------------------------------


def rotvec_quat(v: FloatArray) -> FloatArray:
    """(..., 4) unit quaternions (w, x, y, z) of (..., 3) rotation vectors."""
    th = np.linalg.norm(v, axis=-1, keepdims=True)
    k = np.where(th > 1e-9, np.sin(0.5 * th) / np.maximum(th, 1e-300), 0.5 - th * th / 48.0)
    return np.concatenate([np.cos(0.5 * th), v * k], axis=-1)


def quat_rotvec(q: FloatArray) -> FloatArray:
    """(..., 3) rotation vectors (angle at most pi) of (..., 4) unit quaternions."""
    q = np.where(q[..., :1] < 0.0, -q, q)
    n = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    th = 2.0 * np.arctan2(n, q[..., :1])
    k = np.where(n > 1e-9, th / np.maximum(n, 1e-300), 2.0)
    return np.asarray(q[..., 1:] * k, dtype=np.float64)


def quat_mul(a: FloatArray, b: FloatArray) -> FloatArray:
    """The Hamilton products a b of (..., 4) quaternions (b applied first)."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw],
                    axis=-1)


def quat_conj(q: FloatArray) -> FloatArray:
    """The conjugates (the inverse rotations) of (..., 4) unit quaternions."""
    return np.asarray(q * np.array([1.0, -1.0, -1.0, -1.0]), dtype=np.float64)


def rot6(v: FloatArray) -> FloatArray:
    """(..., 6): the first two columns of the rotation matrices of (..., 3) rotation vectors
    (continuous, unlike a rotation vector near pi, whose sign flips: the EE pointing down)."""
    w, x, y, z = (rotvec_quat(v)[..., i] for i in range(4))
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y),
                     2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], axis=-1)


def rotation_between(frm: FloatArray, to: FloatArray) -> FloatArray:
    """The rotation vector of ``frm``^-1 ``to`` (both (..., 3) rotation vectors): the turn from
    one orientation to the other in the first's frame, short even where the two vectors are
    near pi with opposite signs (the same orientation)."""
    return quat_rotvec(quat_mul(quat_conj(rotvec_quat(frm)), rotvec_quat(to)))


def rotate_by(frm: FloatArray, turn: FloatArray) -> FloatArray:
    """The rotation vector of ``frm`` turned by ``turn`` in its own frame
    (:func:`rotation_between`'s inverse)."""
    return quat_rotvec(quat_mul(rotvec_quat(frm), rotvec_quat(turn)))
