"""Sliding surface and switching functions.

The paper prints s = e' - Lambda e (eq. 10) but its eq. (12)/(16) and the Lyapunov argument need the stable form;
we use s = e' + Lambda e, so that s = 0 gives e' = -Lambda e (exponential convergence), and subtract the switching
term in the law (see docs/control-law.md).
"""
from __future__ import annotations

import numpy as np

from ..frames import wrap_pi


def wrap_angle_error(e: np.ndarray) -> np.ndarray:
    """Wrap the angle channels (3..5) of a generalized error to [-pi, pi) (frames.wrap_pi)."""
    out = np.array(e, dtype=float)
    out[3:] = [wrap_pi(float(v)) for v in out[3:]]
    return out


def sliding_surface(e: np.ndarray, e_dot: np.ndarray, lambda_per_s: np.ndarray) -> np.ndarray:
    """s = e' + Lambda e (Lambda diagonal, given as a vector)."""
    return e_dot + lambda_per_s * e


def saturation(x: np.ndarray) -> np.ndarray:
    """sat(x): x inside [-1, 1], sign(x) outside."""
    return np.clip(x, -1.0, 1.0)


def switching(s: np.ndarray, mode: str, boundary_layer: np.ndarray, kappa: np.ndarray) -> np.ndarray:
    """Continuous switching function: 'sat' -> sat(s/phi) (SMC, eq. 13); 'tanh' -> tanh(kappa s) (eq. 16)."""
    if mode == "sat":
        return saturation(s / boundary_layer)
    if mode == "tanh":
        return np.tanh(kappa * s)
    raise ValueError(f"unknown switching mode {mode!r}")
