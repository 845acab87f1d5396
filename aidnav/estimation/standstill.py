r"""Standstill detection on the IMU: a generalized likelihood-ratio test (GLRT).

For a window of ``W`` samples the test statistic (Skog et al. 2010, "Zero-velocity
detection: an algorithm evaluation", IEEE Trans. Biomed. Eng. 57(11)) is

``T = (1 / W) sum_j ( |f_j - g u|^2 / sigma_f^2 + |omega_j|^2 / sigma_w^2 )``,
``u = mean(f) / |mean(f)|`` (``g`` the local gravity, or the window's ``|mean(f)|``),

the log-likelihood ratio of "at rest" (specific force ``g`` along one fixed direction, no
rotation) against "moving" for white sensor noise of sigmas ``sigma_f`` [m/s^2] and
``sigma_w`` [rad/s] per sample and axis. At rest ``W T`` is chi-square with about
``6 W - 2`` degrees of freedom, so ``T`` is close to 6; the window is declared at rest when
``T < threshold``. The default threshold is the 0.999 quantile of that chi-square divided
by ``W``: a window of white noise alone passes with probability 0.999; vibration above the
given sigmas (an idling engine) raises ``T``, which the sigmas given to the detector, not
the IMU's datasheet noise, have to cover. Stops are the runs of windows at rest lasting at
least ``min_duration_s``; the first and last ``margin_s`` of each are dropped (the vehicle
settles and starts).

To an IMU alone a drive at constant velocity on a smooth road is a stop (a fixed specific
force, no rotation). :func:`confirmed` cuts from the stops the times at which a speed sensor
says the vehicle moves: an odometer speed or a GNSS velocity that is not zero at the
chi-square gate of its own sigmas (probability 0.9999: 3.9 sigma for an odometer, 4.6 sigma
of each axis for a GNSS velocity), each sample holding for half the sample spacing around it.
Where no speed sample is near (a GNSS outage), the IMU's stop stands.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from aidnav.errors import field_error


@dataclass(frozen=True)
class StandstillDetector:
    """GLRT standstill detector (see the module docstring).

    Parameters
    ----------
    sigma_f_mps2 : float
        Specific-force noise per sample and axis at rest [m/s^2], > 0.
    sigma_w_radps : float
        Angular-rate noise per sample and axis at rest [rad/s], > 0.
    window_s : float
        Test window [s], > 0.
    threshold : float, optional
        Threshold on ``T``; default the 0.999 chi-square quantile of ``6 W - 2`` degrees of
        freedom over ``W``.
    min_duration_s : float
        Shortest stop reported [s], >= 0.
    margin_s : float
        Time dropped at either end of a stop [s], >= 0.
    gravity_mps2 : float, optional
        Magnitude of gravity at the site [m/s^2]; ``None`` takes each window's mean specific
        force magnitude (an accelerometer scale error then does not hide a stop; the test
        is then one of a constant direction and no rotation).
    """

    sigma_f_mps2: float
    sigma_w_radps: float
    window_s: float = 0.5
    threshold: float | None = None
    min_duration_s: float = 2.0
    margin_s: float = 0.5
    gravity_mps2: float | None = None

    def __post_init__(self):
        for key in ("sigma_f_mps2", "sigma_w_radps", "window_s", "gravity_mps2"):
            v = getattr(self, key)
            if v is None and key == "gravity_mps2":
                continue
            if not (np.isfinite(v) and v > 0):
                raise field_error(f"standstill.{key}", "> 0", v)
        for key in ("min_duration_s", "margin_s"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v >= 0):
                raise field_error(f"standstill.{key}", ">= 0 [s]", v)
        if self.threshold is not None and not (np.isfinite(self.threshold) and self.threshold > 0):
            raise field_error("standstill.threshold", "> 0", self.threshold)

    def window_samples(self, dt_s: float) -> int:
        """Samples per test window for samples ``dt_s`` [s] apart (at least 2)."""
        return max(2, int(round(self.window_s / dt_s)))

    def statistic(self, t_s, f_b, omega_ib_b) -> tuple[np.ndarray, np.ndarray]:
        """Window centres [s] and ``T`` of consecutive non-overlapping windows."""
        t, f, w = (np.asarray(a, dtype=float) for a in (t_s, f_b, omega_ib_b))
        W = self.window_samples(float(np.median(np.diff(t))))
        m = len(t) // W
        f = f[: m * W].reshape(m, W, 3)
        w = w[: m * W].reshape(m, W, 3)
        mean = f.mean(axis=1)
        norm = np.linalg.norm(mean, axis=1, keepdims=True)
        g = norm if self.gravity_mps2 is None else self.gravity_mps2
        rf = f - (g * mean / norm)[:, None, :]
        T = (np.sum(rf**2, axis=(1, 2)) / self.sigma_f_mps2**2 + np.sum(w**2, axis=(1, 2)) / self.sigma_w_radps**2) / W
        return t[: m * W].reshape(m, W).mean(axis=1), T

    def level(self, dt_s: float) -> float:
        """The threshold used for samples ``dt_s`` apart."""
        if self.threshold is not None:
            return float(self.threshold)
        W = self.window_samples(dt_s)
        return float(chi2.ppf(0.999, 6 * W - 2) / W)

    def stops(self, t_s, f_b, omega_ib_b) -> np.ndarray:
        """The detected stops as (k, 2) start and end times [s]."""
        t = np.asarray(t_s, dtype=float)
        dt = float(np.median(np.diff(t)))
        W = self.window_samples(dt)
        centres, T = self.statistic(t, f_b, omega_ib_b)
        rest = T < self.level(dt)
        out = []
        edges = np.flatnonzero(np.diff(np.concatenate([[0], rest.astype(np.int8), [0]])))
        for a, b in zip(edges[::2], edges[1::2]):
            t0 = t[a * W] + self.margin_s
            t1 = t[min(b * W, len(t)) - 1] - self.margin_s
            if t1 - t0 >= self.min_duration_s:
                out.append((t0, t1))
        return np.array(out, dtype=float).reshape(-1, 2)


def epochs_in(stops: np.ndarray, t_s, interval_s: float) -> np.ndarray:
    """Epochs on the multiples of ``interval_s`` [s] inside the intervals ``stops`` (k, 2) [s]
    (a fixed grid, that of the knots of a simulated creep, :mod:`aidnav.truth.ride`)."""
    if not (np.isfinite(interval_s) and interval_s > 0):
        raise field_error("standstill.interval_s", "> 0 [s]", interval_s)
    out = [interval_s * np.arange(np.ceil(a / interval_s - 1e-9), np.floor(b / interval_s + 1e-9) + 1) for a, b in stops]
    t = np.asarray(t_s, dtype=float)
    e = np.concatenate(out) if out else np.zeros(0)
    return e[(e >= t[0]) & (e <= t[-1])]


def confirmed(stops: np.ndarray, speeds, probability: float = 0.9999, min_duration_s: float = 0.0) -> np.ndarray:
    """The parts of ``stops`` (k, 2) [s] that no speed sensor contradicts (see the module docstring).

    Parameters
    ----------
    stops : (k, 2) ndarray
        Start and end times [s] of the IMU's stops.
    speeds : sequence of (t_s, v_mps, sigma_mps)
        Speed records: epochs (m,) [s], increasing, velocities (m, d) [m/s] (an odometer's
        speed, d = 1; a GNSS velocity, d = 3) and their sigmas (m, d) or (d,) [m/s].
    probability : float
        A sample says "moving" when ``sum((v / sigma)^2)`` exceeds the chi-square quantile of
        this probability (d dof); it holds for half the sample spacing to either side.
    min_duration_s : float
        Shortest part kept [s].

    Returns
    -------
    (j, 2) ndarray
    """
    if not (np.isfinite(probability) and 0.0 < probability < 1.0):
        raise field_error("standstill.speed_gate_probability", "in (0, 1)", probability)
    cuts = [np.zeros((0, 2))]
    for t_s, v_mps, sigma_mps in speeds:
        t = np.asarray(t_s, dtype=float)
        if len(t) < 2:
            continue
        v = np.asarray(v_mps, dtype=float).reshape(len(t), -1)
        d2 = np.sum((v / np.asarray(sigma_mps, dtype=float)) ** 2, axis=1)
        moving = t[d2 > chi2.ppf(probability, v.shape[1])]
        half = 0.5 * float(np.median(np.diff(t)))
        cuts.append(np.stack([moving - half, moving + half], axis=1))
    cut = np.concatenate(cuts)
    cut = cut[np.argsort(cut[:, 0])]
    out = []
    for a, b in np.asarray(stops, dtype=float).reshape(-1, 2):
        start = a
        for c0, c1 in cut[(cut[:, 1] > a) & (cut[:, 0] < b)]:
            if c0 - start >= min_duration_s and c0 > start:
                out.append((start, c0))
            start = max(start, c1)
        if b - start >= min_duration_s and b > start:
            out.append((start, b))
    return np.array(out, dtype=float).reshape(-1, 2)
