"""The range block's outputs: its tables (beacons, calibration, clocks), calibration entries and
diagnostics (a part of :class:`fgnav.graph.range_block.RangeBlock`)."""
from __future__ import annotations

import logging

import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import X

from ..sensors.ranges import dilution_of_precision

log = logging.getLogger("fgnav")


class RangeOutputs:
    """Tables, calibration entries and diagnostics of the range block (its attributes are the block's)."""

    def tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        """``range_residuals``, ``range_beacons``, ``range_calibration`` and for TOA ``range_clock``, ``range_dop``."""
        st = self.stream
        n = len(st)
        pred = np.full(n, np.nan)
        rows = self._all_rows(values)
        if len(rows):
            pred[rows] = self.evaluate(values, rows)["pred"]
        used = np.zeros(n, bool)
        used[rows] = True
        res = pred - st.range_m
        resid = {"t_s": st.t_s, "sensor": np.full(n, "ranges"), "beacon_id": self.ids[st.beacon]}
        if self.kind == "tdoa":
            resid["ref_beacon_id"] = self.ids[st.ref]
        resid.update(range_m=st.range_m, sigma_m=st.sigma_m, predicted_m=pred, residual_m=res,
                     residual_sigma=res / st.sigma_m, weight=np.where(used, self.weights, np.nan), used=used)
        out = {"range_residuals": pd.DataFrame(resid)}
        out["range_beacons"] = self._beacon_table(values, marginals, res / st.sigma_m, used)
        if self.n_cal:
            out["range_calibration"] = self._calibration_table(values, marginals)
        if self.kind == "toa":
            out.update(self._clock_tables(values, marginals))
        return out

    def _beacon_table(self, values, marginals, rs, used) -> pd.DataFrame:
        st = self.stream
        nb = len(self.beacons)
        pos = self._beacon_w(values, np.arange(nb))
        sig = np.zeros((nb, 3))
        for j in range(nb):
            if not self.ready[j]:
                sig[j] = np.nan
            elif self.has_var[j]:
                if marginals is not None and values.exists(self.key_beacon(j)):
                    sig[j, : self.dims] = np.sqrt(np.diag(marginals.covariance(self.key_beacon(j))))
                else:
                    sig[j] = np.nan
        if self.dims == 2:
            sig[:, 2] = np.nan
            pos[:, 2] = np.nan
        nr = np.array([int(((st.beacon == j) | (st.ref == j)).sum()) for j in range(nb)])
        rms = np.array([float(np.sqrt(np.mean(rs[used & ((st.beacon == j) | (st.ref == j))] ** 2)))
                        if (used & ((st.beacon == j) | (st.ref == j))).any() else np.nan for j in range(nb)])
        return pd.DataFrame({
            "beacon_id": self.ids, "status": self.status, "e_m": pos[:, 0], "n_m": pos[:, 1], "u_m": pos[:, 2],
            "sigma_e_m": sig[:, 0], "sigma_n_m": sig[:, 1], "sigma_u_m": sig[:, 2],
            "prior_sigma_e_m": self.prior_sigma[:, 0], "prior_sigma_n_m": self.prior_sigma[:, 1],
            "prior_sigma_u_m": self.prior_sigma[:, 2], "ranges": nr, "rms_residual_sigma": rms,
        })

    def _calibration_table(self, values, marginals) -> pd.DataFrame:
        cal = self._calibration(values)
        if marginals is not None and values.exists(self.key_cal):
            P = marginals.covariance(self.key_cal)
            sig = np.sqrt(np.diag(P))
        else:
            sig = np.full(self.n_cal, np.nan)
        unit = np.array([1.0 if k == "offset" else 1e6 for k in self.cal_kinds])
        return pd.DataFrame({
            "state": self.cal_names, "kind": self.cal_kinds, "unit": ["m" if k == "offset" else "ppm" for k in self.cal_kinds],
            "value": cal * unit, "sigma": sig * unit, "prior_sigma": self.cal_sigma * unit,
            # 1 - posterior/prior sigma: 0 when the data say nothing about the state, 1 when they fix it
            "estimability": 1.0 - sig / self.cal_sigma,
        })

    def _clock_tables(self, values, marginals) -> dict[str, pd.DataFrame]:
        ms = [m for m in range(len(self.epoch_t)) if values.exists(self.key_clock(m))]
        c = np.array([values.atVector(self.key_clock(m))[0] for m in ms])
        sc = (np.array([np.sqrt(marginals.covariance(self.key_clock(m))[0, 0]) for m in ms])
              if marginals is not None else np.full(len(ms), np.nan))
        out = {"range_clock": pd.DataFrame({"t_s": self.epoch_t[ms], "clock_m": c, "sigma_clock_m": sc})}
        if marginals is not None and ms:
            rows = []
            st = self.stream
            for m, s_c in zip(ms, sc, strict=False):
                i = int(self.timeline.kf_of_epoch[m])
                pose = values.atPose3(X(i))
                R = pose.rotation().matrix()
                C_nw = self.frame.R_wn_at(pose.translation()).T
                A = C_nw @ R
                P = A @ marginals.covariance(X(i))[3:, 3:] @ A.T
                Pfull = np.zeros((4, 4))
                Pfull[:3, :3] = P
                Pfull[3, 3] = s_c**2
                sel = (self.epoch_of == m) & self.usable()
                sigma = float(np.median(st.sigma_m[sel])) if sel.any() else np.nan
                d = dilution_of_precision(Pfull, sigma)
                rows.append({"t_s": float(self.epoch_t[m]), "ranges": int(sel.sum()), "sigma_m": sigma, **d})
            out["range_dop"] = pd.DataFrame(rows)
        return out

    def diagnostics(self, sol=None) -> list[str]:
        """Notes for the run summary (initialisation of beacons, settings changed)."""
        return list(self.notes)

    def calibration_entries(self, values, marginals) -> list[dict]:
        """Range offsets and scale factors for the run's calibration report (:mod:`fgnav.calibration`)."""
        if not self.n_cal:
            return []
        cal = self._calibration(values)
        sig = (np.sqrt(np.diag(marginals.covariance(self.key_cal))) if marginals is not None and values.exists(self.key_cal)
               else np.full(self.n_cal, np.nan))
        out = []
        for k in range(self.n_cal):
            f, unit = (1.0, "m") if self.cal_kinds[k] == "offset" else (1e6, "ppm")
            out.append({"name": "ranges." + self.cal_names[k].replace(" ", "_").replace("(", "").replace(")", ""),
                        "unit": unit, "estimate": np.array([cal[k] * f]), "sigma": np.array([sig[k] * f]),
                        "prior_sigma": np.array([self.cal_sigma[k] * f]), "t_s": np.array([float(self.epoch_t[0])]),
                        "constant": True})
        return out
