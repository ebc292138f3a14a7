"""Success criteria and the accuracy metrics, defined once (paper, "Evaluation Metrics")."""

from __future__ import annotations

import numpy as np

from .envs import SUCCESS_THRESHOLD

AXES = ("x", "y", "z")


def is_success(distance: np.ndarray | float, threshold: float = SUCCESS_THRESHOLD) -> np.ndarray:
    """Eq. 13: ||s - g|| < 0.05 m."""
    return np.asarray(distance) < threshold


def r2_per_axis(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """Coefficient of determination per column: 1 - SS_res / SS_tot (scikit-learn's ``r2_score``,
    ``multioutput='raw_values'``)."""
    y_true, y_pred = _pair(y_true, y_pred)
    ss_res = ((y_true - y_pred) ** 2).sum(axis=0)
    ss_tot = ((y_true - y_true.mean(axis=0)) ** 2).sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(ss_tot > 0, 1.0 - ss_res / ss_tot, np.where(ss_res == 0, 1.0, 0.0))


def mse_per_axis(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """Mean squared error per column (axis): mean over rows of (y_true - y_pred)^2."""
    y_true, y_pred = _pair(y_true, y_pred)
    return ((y_true - y_pred) ** 2).mean(axis=0)


def first_crossing(curve: np.ndarray, threshold: float) -> int | None:
    """The first step (1-based) at which ``curve`` exceeds ``threshold``, or None if it never does."""
    above = np.flatnonzero(np.asarray(curve) > threshold)
    return int(above[0]) + 1 if len(above) else None


def _pair(y_true, y_pred):
    y_true = np.asarray(y_true, dtype=float)
    y_pred = np.asarray(y_pred, dtype=float)
    if y_true.shape != y_pred.shape or y_true.ndim != 2 or len(y_true) == 0:
        raise ValueError(f"y_true, y_pred: need equal non-empty (n, axes) arrays, got {y_true.shape} and {y_pred.shape}")
    return y_true, y_pred
