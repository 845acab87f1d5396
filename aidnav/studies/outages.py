"""Fix outages: how far each estimator drifts when the position fixes stop for a while.

``aidnav studies outages SCENARIO.toml --out DIR`` removes the fixes (and the receiver's
velocities) in windows of 15, 30 and 60 s spread over the record, runs every estimator of the scenario on what is left (the EKF, the
RTS pass over it and the factor-graph smoother, for instance) and scores them against the
reference (the truth of a simulation, or the reference track of recorded data such as the RTK
track of the real drive, computed with all its fixes).

Windows
-------
For a gap length ``L`` the windows are ``L`` long and separated by ``R = max(L, 30 s)`` of fixes
(for the filter to settle again), laid end to end from ``settle_s`` after the first fix to
``tail_s`` before the last one (a smoother needs fixes after the gap), at most ``max_gaps``
of them, centred in that span (``settle_s``, ``tail_s`` and ``max_gaps`` are arguments of the
study). A length that does not fit is skipped with the reason in its entry; the others are
still run and written. Instead of lengths, the study takes chosen gaps (``gaps_s``, in seconds
from the first IMU sample).

Scores
------
Times are counted from the first IMU sample (recorded data carry GPST seconds since 1970).
For each gap, the largest horizontal error inside it; over the gaps of one length, the median
and the maximum of those (``DIR/outages.json``: ``{"15": {"ekf": {"median_m", "max_m",
"per_gap_m", "gaps_s", ...}, ...}, ...}``). For an estimator with sigmas, ``covered`` is the fraction of
the epochs inside the gaps whose horizontal error is within ``3 sigma_h``
(``sigma_h = sqrt(sigma_N^2 + sigma_E^2)``; for a circular Gaussian error the probability of
exceeding it is ``exp(-4.5)``, 1.1 %).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from aidnav.errors import ConfigError, DataError
from aidnav.io.results import write_json_atomic
from aidnav.pipeline import build_inputs, run_estimators
from aidnav.progress import progress as progress_bar
from aidnav.records import PositionFixes

RECOVERY_MIN_S = 30.0
"""Shortest stretch of fixes between two gaps [s]."""


def outage_windows(t_first_s: float, t_last_s: float, length_s: float, *, settle_s: float = 60.0, tail_s: float = 20.0, max_gaps: int = 8) -> list[tuple[float, float]]:
    """The ``[start_s, end_s)`` windows of one gap length (module notes).

    Raises
    ------
    ConfigError
        The record is too short for one gap of that length.
    """
    if not (np.isfinite(length_s) and length_s > 0):
        raise ConfigError(f"outages.length_s: expected > 0 [s], got {length_s!r}")
    recovery = max(length_s, RECOVERY_MIN_S)
    a, b = t_first_s + settle_s, t_last_s - tail_s
    n = min(max_gaps, int(np.floor((b - a + recovery) / (length_s + recovery))))
    if n < 1:
        raise ConfigError(
            f"outages.length_s: expected a gap that fits between {a:.1f} s and {b:.1f} s of the record "
            f"({settle_s:g} s to settle, {tail_s:g} s after), got {length_s!r} s"
        )
    used = n * length_s + (n - 1) * recovery
    start = a + 0.5 * (b - a - used)
    return [(start + i * (length_s + recovery), start + i * (length_s + recovery) + length_s) for i in range(n)]


def _outside(t_s: np.ndarray, windows) -> np.ndarray:
    keep = np.ones(len(t_s), dtype=bool)
    for start, end in windows:
        keep &= ~((t_s >= start) & (t_s < end))
    return keep


def without_fixes(fixes: PositionFixes, windows) -> PositionFixes:
    """``fixes`` minus those inside any ``[start_s, end_s)`` window."""
    return fixes.take(_outside(fixes.t_s, windows))


def without_velocity(velocity, windows):
    """GNSS velocities (:class:`aidnav.records.GnssVelocity`, or None) minus those inside any window: an outage of the receiver."""
    if velocity is None:
        return None
    keep = _outside(velocity.t_s, windows)
    return type(velocity)(velocity.t_s[keep], velocity.v_n_mps[keep], velocity.sigma_v_n_mps[keep])


def score_gaps(t_s: np.ndarray, dr_n_m: np.ndarray, sigma_r_n_m: np.ndarray | None, windows) -> dict:
    """Largest horizontal error inside each window; median and maximum over them (module notes)."""
    e_h = np.hypot(dr_n_m[:, 0], dr_n_m[:, 1])
    s_h = None if sigma_r_n_m is None else np.hypot(sigma_r_n_m[:, 0], sigma_r_n_m[:, 1])
    per_gap, sigma_at_max, inside = [], [], np.zeros(len(t_s), dtype=bool)
    for start, end in windows:
        sel = np.flatnonzero((t_s >= start) & (t_s < end))
        if not len(sel):
            raise DataError(f"outages: expected estimates inside the gap [{start:.2f}, {end:.2f}) s, got none (raise output.decimate_hz)")
        worst = sel[np.argmax(e_h[sel])]
        per_gap.append(float(e_h[worst]))
        if s_h is not None:
            sigma_at_max.append(float(s_h[worst]))
        inside[sel] = True
    out = {"median_m": float(np.median(per_gap)), "max_m": float(np.max(per_gap)), "per_gap_m": per_gap, "gaps_s": [list(w) for w in windows]}
    if s_h is not None:
        out["covered"] = float(np.mean(e_h[inside] <= 3.0 * s_h[inside]))
        out["sigma_h_at_max_m"] = sigma_at_max
    return out


def outages_study(
    cfg, out_dir: Path, lengths_s=(15.0, 30.0, 60.0), progress=None, *, settle_s: float = 60.0, tail_s: float = 20.0, max_gaps: int = 8, gaps_s=None
) -> dict:
    """Run the study on a scenario and write ``out_dir/outages.json``.

    Parameters
    ----------
    cfg : aidnav.io.schema.ScenarioConfig
        A scenario with position fixes (simulated or recorded) and a reference.
    out_dir : Path
    lengths_s : sequence of float
        Gap lengths [s].
    progress : callable, optional
        Called with one line of text per finished (or skipped) gap length.
    settle_s, tail_s, max_gaps
        Window layout (:func:`outage_windows`).
    gaps_s : sequence of (float, float), optional
        Chosen gaps ``[start_s, end_s)`` in seconds from the first IMU sample, scored as one
        entry ``"chosen"`` instead of the lengths.

    Returns
    -------
    dict
        The content of ``outages.json``; a skipped length has ``{"skipped": reason}``.

    Raises
    ------
    ConfigError
        No fixes, no reference, or a chosen gap outside the record.
    """
    truth, data = build_inputs(cfg)
    if data.fixes is None or len(data.fixes) < 2:
        raise ConfigError(f"outages: expected a scenario with at least 2 position fixes, got {0 if data.fixes is None else len(data.fixes)}")
    if data.recorded and data.reference is None:
        raise ConfigError("outages: expected a reference to score against ([data.reference] for recorded data), got none")
    t_origin = float(data.imu.t_s[0])  # gap times are counted from the start of the IMU record
    t0 = max(float(data.fixes.t_s[0]), t_origin) - t_origin
    t1 = min(float(data.fixes.t_s[-1]), float(data.imu.t_s[-1])) - t_origin
    if gaps_s is not None:
        chosen = [(float(a), float(b)) for a, b in gaps_s]
        for a, b in chosen:
            if not t0 <= a < b <= t1:
                raise ConfigError(f"outages.gap: expected start < end within the fixes, {t0:.1f} to {t1:.1f} s of the record, got [{a!r}, {b!r}] s")
        plans = {"chosen": chosen}
    else:
        plans = {}
        for length in lengths_s:
            try:
                plans[f"{length:g}"] = outage_windows(t0, t1, float(length), settle_s=settle_s, tail_s=tail_s, max_gaps=max_gaps)
            except ConfigError as exc:
                plans[f"{length:g}"] = str(exc)
    result = {}
    for key, windows in progress_bar(plans.items(), "outages", len(plans), "gap length"):
        if isinstance(windows, str):
            result[key] = {"skipped": windows}
            if progress is not None:
                progress(f"{key} s gaps: skipped: {windows}")
            continue
        absolute = [(a + t_origin, b + t_origin) for a, b in windows]
        gapped = replace(data, fixes=without_fixes(data.fixes, absolute), gnss_velocity=without_velocity(data.gnss_velocity, absolute))
        entry = {}
        for name, arrays, _ in run_estimators(cfg, truth, gapped):
            entry[name] = score_gaps(arrays["t_s"] - t_origin, arrays["dr_n_m"], arrays.get("sigma_r_n_m"), windows)
        result[key] = entry
        if progress is not None:
            progress(f"{key} gaps: " + ", ".join(f"{n} median {v['median_m']:.3g} m" for n, v in entry.items()))
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "outages.json", result)
    return result
