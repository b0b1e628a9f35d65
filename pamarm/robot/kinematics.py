"""Analytic forward kinematics of the tool point (paper fig:system b, ``ssec:maxvelacc``).

Chain (lengths from ``arm.xml``): DoF1 about z at the base, DoF2 about y at
``D2 = 0.075`` m above it, DoF3 about y at ``D3 = 0.405`` m along the upper arm, DoF4 about
the forearm's axis at ``D4 = 0.03`` m beyond DoF3, and the tool ``D_TOOL = 0.26`` m
further along that axis (so the tool point does not move with DoF4). At ``q = 0`` the arm
points straight up.
"""

from __future__ import annotations

import numpy as np

D2 = 0.075  # m, DoF2 axis above DoF1 (pamy1 model)
D3 = 0.405  # m, DoF3 axis along the upper arm (pamy1 model)
D4 = 0.03  # m, DoF4 housing beyond DoF3
D_TOOL = 0.26  # m, tool point beyond the DoF4 housing: 0.19 m handle + ~0.1 m end effector


def forward(q: np.ndarray) -> np.ndarray:
    """Tool-point position, m, for joint angles ``q`` of shape (..., 4) rad; returns (..., 3)."""
    q = np.asarray(q, dtype=float)
    q1, q2, q23 = q[..., 0], q[..., 1], q[..., 1] + q[..., 2]
    reach = D3 * np.sin(q2) + (D4 + D_TOOL) * np.sin(q23)
    height = D2 + D3 * np.cos(q2) + (D4 + D_TOOL) * np.cos(q23)
    return np.stack([reach * np.cos(q1), reach * np.sin(q1), height], axis=-1)


def tool_velocity(q: np.ndarray, dq: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Tool-point velocity ``J(q) dq``, m/s, with a central-difference Jacobian; (..., 4) -> (..., 3)."""
    q = np.asarray(q, dtype=float)
    dq = np.asarray(dq, dtype=float)
    v = np.zeros((*q.shape[:-1], 3))
    for j in range(q.shape[-1]):
        e = np.zeros(q.shape[-1])
        e[j] = h
        v += (forward(q + e) - forward(q - e)) / (2 * h) * dq[..., j : j + 1]
    return v
