"""What the forward filter keeps for the smoother and the output: keyframe times only.

Per keyframe ``i``: the predicted (before the update at ``i``) and filtered (after it) nominal
states; the filtered covariance; and, when a smoother will run, the predicted covariance and the
error-state transition ``Phi_i`` from the filtered state at ``i - 1`` to the predicted one at ``i``
(the product of the IMU-rate covariance steps in between).  Memory: ``3 n^2`` floats per keyframe
with a smoother (14 kB for n = 24), ``n^2`` without.
"""
from __future__ import annotations

import numpy as np

from .state import NominalState


class StateArrays:
    """Nominal states at the keyframes, one array per component (frames as :class:`NominalState`)."""

    def __init__(self, K: int, n_cal: int = 0):
        self.R_wb = np.empty((K, 3, 3))
        self.p_w = np.empty((K, 3))
        self.v_w = np.empty((K, 3))
        self.b = np.empty((K, 6))
        self.m = np.empty((K, 6))
        self.g_n = np.empty((K, 3))
        self.c = np.empty((K, n_cal))

    def __setitem__(self, i: int, x: NominalState) -> None:
        self.R_wb[i] = x.R_wb
        self.p_w[i] = x.p_w
        self.v_w[i] = x.v_w
        self.b[i] = x.b
        self.m[i] = x.m
        self.g_n[i] = x.g_n
        self.c[i] = x.c

    def __getitem__(self, i: int) -> NominalState:
        return NominalState(self.R_wb[i].copy(), self.p_w[i].copy(), self.v_w[i].copy(), self.b[i].copy(),
                            self.m[i].copy(), self.g_n[i].copy(), self.c[i].copy())

    def __len__(self) -> int:
        return len(self.p_w)


class KeyframeHistory:
    """Stored filter quantities at ``K`` keyframes for an ``n``-state filter."""

    def __init__(self, K: int, n: int, for_smoother: bool = True, n_cal: int = 0):
        self.for_smoother = for_smoother
        self.x_pred = StateArrays(K, n_cal)
        self.x_filt = StateArrays(K, n_cal)
        self.P_filt = np.empty((K, n, n))
        self.P_pred = np.empty((K, n, n)) if for_smoother else None
        self.Phi = np.empty((K, n, n)) if for_smoother else None
        if for_smoother:
            self.Phi[0] = np.eye(n)

    def store_predicted(self, i: int, x: NominalState, P: np.ndarray, Phi: np.ndarray | None) -> None:
        self.x_pred[i] = x
        if self.for_smoother:
            self.P_pred[i] = P
            if Phi is not None:
                self.Phi[i] = Phi

    def store_filtered(self, i: int, x: NominalState, P: np.ndarray) -> None:
        self.x_filt[i] = x
        self.P_filt[i] = P

    @property
    def nbytes(self) -> int:
        arrs = [self.P_filt, self.P_pred, self.Phi]
        return int(sum(a.nbytes for a in arrs if a is not None))
