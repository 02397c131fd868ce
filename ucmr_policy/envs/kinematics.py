"""Inverse kinematics for both performers: damped least squares on the MuJoCo model itself.

One solver serves the 6-DoF UR5 and the redundant 7-DoF human arm (whose spare DoF is pulled
towards a relaxed posture), so end-effector actions mean the same thing for both performers.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from ucmr_policy.envs.scene import PerformerHandles


def tilt_rotation(tilt_rad: float) -> np.ndarray:
    """Container orientation: upright, tilted about world y so its +x lip goes down."""
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def tilt_quat(tilt_rad: float) -> np.ndarray:
    """`tilt_rotation` as a unit quaternion (w, x, y, z), the form the IK takes."""
    return np.array((math.cos(tilt_rad / 2), 0.0, math.sin(tilt_rad / 2), 0.0))


class DampedLeastSquaresIK:
    """Solves joint targets that put a performer's tool site at a position and orientation.

    It runs every control tick and usually converges in one to three iterations, so an iteration
    is a handful of calls on preallocated buffers: MuJoCo's kinematics and Jacobian, its small
    matrix routines, and a Cholesky solve of the damped 6x6 system (J J^T + damping I is positive
    definite).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        handles: PerformerHandles,
        rest_qpos: np.ndarray,
        damping: float = 1e-3,
        nullspace_gain: float = 0.05,
    ):
        self.model = model
        self.data = mujoco.MjData(model)  # scratch: IK never touches the simulated state
        self.h = handles
        self.rest = np.asarray(rest_qpos, dtype=float)
        self.damping = damping
        self.nullspace_gain = nullspace_gain
        n = len(handles.qpos_adr)
        self._redundant = n > 6  # the human arm: its spare DoF drifts towards the rest posture
        self._low = handles.joint_ranges[:, 0].copy()
        self._high = handles.joint_ranges[:, 1].copy()
        self._site_pos = self.data.site_xpos[handles.tcp_site]  # views into the scratch data
        self._site_mat = self.data.site_xmat[handles.tcp_site]
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._jac = np.zeros((6, n))
        self._err = np.zeros(6)  # position error (world), rotation error (world, axis * angle)
        self._err_pos, self._err_rot = self._err[:3], self._err[3:]
        self._site_quat = np.zeros(4)
        self._quat_err = np.zeros(3)
        self._normal = np.zeros((6, 6))  # J J^T + damping I, then its Cholesky factor
        self._regularizer = damping * np.eye(6)
        self._rhs = np.zeros(6)
        self._solution = np.zeros(6)
        self._dq = np.zeros(n)

    def solve(
        self,
        q_init: np.ndarray,
        target_pos: np.ndarray,
        target_quat: np.ndarray,
        iterations: int = 12,
        tol: float = 1e-4,
    ) -> tuple[np.ndarray, float]:
        """Returns joint positions and the remaining position error (m)."""
        m, d, h = self.model, self.data, self.h
        err_pos, quat_err = self._err_pos, self._quat_err
        q = np.minimum(np.maximum(q_init, self._low), self._high)
        pos_err = math.inf
        for _ in range(iterations):
            d.qpos[h.qpos_index] = q
            mujoco.mj_kinematics(m, d)
            np.subtract(target_pos, self._site_pos, out=err_pos)
            mujoco.mju_mat2Quat(self._site_quat, self._site_mat)
            mujoco.mju_subQuat(quat_err, target_quat, self._site_quat)
            pos_err = math.sqrt(err_pos.dot(err_pos))
            # |R e| = |e|: the rotation error's size needs no rotating into the world frame.
            if pos_err < tol and math.sqrt(quat_err.dot(quat_err)) < 1e-3:  # 0.1 mm, 0.06 deg
                break
            # subQuat gives the error in the site frame; the Jacobian is in the world frame.
            mujoco.mju_mulMatVec3(self._err_rot, self._site_mat, quat_err)
            q += self._step(q)
            np.maximum(q, self._low, out=q)
            np.minimum(q, self._high, out=q)
        return q, pos_err

    def _step(self, q: np.ndarray) -> np.ndarray:
        """Damped least squares dq = J^T (J J^T + damping I)^-1 e, for kinematics computed at q.

        A redundant arm adds v = gain (rest - q) through the null space, (I - J^+ J) v with
        J^+ = J^T (J J^T + damping I)^-1. Both terms share one solve:
        dq = v + J^T (J J^T + damping I)^-1 (e - J v).
        """
        m, d, h, jac, dq = self.model, self.data, self.h, self._jac, self._dq
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, self._jacp, self._jacr, h.tcp_site)
        jac[:3] = self._jacp[:, h.dof_index]
        jac[3:] = self._jacr[:, h.dof_index]
        mujoco.mju_mulMatMatT(self._normal, jac, jac)
        self._normal += self._regularizer
        mujoco.mju_cholFactor(self._normal, 0.0)
        if not self._redundant:
            mujoco.mju_cholSolve(self._solution, self._normal, self._err)
            mujoco.mju_mulMatTVec(dq, jac, self._solution)
            return dq
        pull = self.nullspace_gain * (self.rest - q)
        mujoco.mju_mulMatVec(self._rhs, jac, pull)
        np.subtract(self._err, self._rhs, out=self._rhs)
        mujoco.mju_cholSolve(self._solution, self._normal, self._rhs)
        mujoco.mju_mulMatTVec(dq, jac, self._solution)
        dq += pull
        return dq

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position and orientation for joint positions q."""
        self.data.qpos[self.h.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.h.tcp_site].copy(), self.data.site_xmat[self.h.tcp_site].reshape(3, 3).copy()
