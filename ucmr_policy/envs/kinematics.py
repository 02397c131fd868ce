"""Inverse kinematics for both performers: damped least squares on the MuJoCo model itself.

One solver serves the 6-DoF UR5 and the redundant 7-DoF human arm (whose spare DoF is pulled
towards a relaxed posture), so end-effector actions mean the same thing for both performers.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ucmr_policy.envs.scene import PerformerHandles


def tilt_rotation(tilt_rad: float) -> np.ndarray:
    """Container orientation: upright, tilted about world y so its +x lip goes down."""
    c, s = np.cos(tilt_rad), np.sin(tilt_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class DampedLeastSquaresIK:
    """Solves joint targets that put a performer's tool site at a position and orientation."""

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
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        self._err = np.zeros(6)
        self._quat_err = np.zeros(3)

    def solve(
        self,
        q_init: np.ndarray,
        target_pos: np.ndarray,
        target_mat: np.ndarray,
        iterations: int = 12,
        tol: float = 1e-4,
    ) -> tuple[np.ndarray, float]:
        """Returns joint positions and the remaining position error (m)."""
        m, d, h = self.model, self.data, self.h
        q = np.clip(np.asarray(q_init, dtype=float).copy(), h.joint_ranges[:, 0], h.joint_ranges[:, 1])
        target_quat = np.zeros(4)
        mujoco.mju_mat2Quat(target_quat, np.asarray(target_mat, dtype=float).ravel())
        site_quat = np.zeros(4)
        pos_err = np.inf
        for _ in range(iterations):
            d.qpos[h.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            self._err[:3] = target_pos - d.site_xpos[h.tcp_site]
            mujoco.mju_mat2Quat(site_quat, d.site_xmat[h.tcp_site])
            mujoco.mju_subQuat(self._quat_err, target_quat, site_quat)
            # subQuat gives the error in the site frame; the Jacobian is in the world frame.
            self._err[3:] = d.site_xmat[h.tcp_site].reshape(3, 3) @ self._quat_err
            pos_err = float(np.linalg.norm(self._err[:3]))
            if pos_err < tol and np.linalg.norm(self._err[3:]) < 1e-3:  # 0.1 mm, 0.06 deg
                break
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, h.tcp_site)
            jac = np.vstack([self._jacp[:, h.dof_adr], self._jacr[:, h.dof_adr]])
            jjt = jac @ jac.T + self.damping * np.eye(6)
            dq = jac.T @ np.linalg.solve(jjt, self._err)
            if len(q) > 6:  # redundant arm: drift towards the relaxed posture in the null space
                pinv = jac.T @ np.linalg.solve(jjt, np.eye(6))
                dq += (np.eye(len(q)) - pinv @ jac) @ (self.nullspace_gain * (self.rest - q))
            q = np.clip(q + dq, h.joint_ranges[:, 0], h.joint_ranges[:, 1])
        return q, pos_err

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tool position and orientation for joint positions q."""
        self.data.qpos[self.h.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.h.tcp_site].copy(), self.data.site_xmat[self.h.tcp_site].reshape(3, 3).copy()
