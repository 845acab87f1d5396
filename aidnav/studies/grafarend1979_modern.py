"""The report's questions answered with aidnav's real models.

Each :class:`ModernCase` is one run of a scenario with ``--set`` overrides. The free-INS cases fly
``scenarios/free-inertial.toml`` (1 h, 250 m/s cruise with turns, climb and descent through an
anomalous gravity field) with its three estimators -- the free INS with true, normal and
gradiometer-integrated gravity -- and vary the IMU (perfect / navigation grade) and the sampling
clock (off, 1 us, 100 us interval jitter). The EKF cases fly ``scenarios/cruise-gradiometer.toml``
(the same flight, navigation-grade IMU, airborne gradiometer, one fix at the start) with and
without the barometer: the report's recommendation of Kalman filtering and height aiding. The
findings compare the runs with the report's conclusions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from aidnav.io.results import write_atomic
from aidnav.io.scenario import load_scenario
from aidnav.pipeline import run_scenario

__all__ = ["SCENARIO", "ModernCase", "MODERN_CASES", "modern_study", "findings", "plot_modern"]

SCENARIO = Path(__file__).resolve().parents[2] / "scenarios" / "free-inertial.toml"
"""The 1 h free-inertial scenario of the repository."""
EKF_SCENARIO = SCENARIO.with_name("cruise-gradiometer.toml")
"""The same flight with baro- and gradiometer-aided EKFs."""

NAV = ("sensors.imu.preset=navigation-grade",)
CLOCK_1US = ("sensors.clock.enabled=true", "sensors.clock.interval_jitter_s=1e-6")
CLOCK_100US = ("sensors.clock.enabled=true", "sensors.clock.interval_jitter_s=1e-4")


@dataclass(frozen=True)
class ModernCase:
    """One pipeline run: a name, its ``--set`` overrides, the question it answers and its scenario."""

    name: str
    overrides: tuple[str, ...]
    question: str
    scenario: Path = SCENARIO


MODERN_CASES: tuple[ModernCase, ...] = (
    ModernCase("perfect-imu", (), "gravity alone: is the gravity-induced position error negligible?"),
    ModernCase("nav-grade", NAV, "gravity against realistic inertial sensor errors"),
    ModernCase("nav-grade-clock-1us", NAV + CLOCK_1US, "a realistic clock: does the timer error dominate?"),
    ModernCase("nav-grade-clock-100us", NAV + CLOCK_100US, "a poor clock (1 % of the 10 ms interval)"),
    ModernCase("ekf-baro", CLOCK_1US, "Kalman filtering with height aiding: is the Z channel tamed?", EKF_SCENARIO),
    ModernCase("ekf-no-baro", CLOCK_1US + ("sensors.baro.enabled=false",), "the same filters without the barometer", EKF_SCENARIO),
)


def modern_study(out_dir: Path, cases: tuple[ModernCase, ...] = MODERN_CASES) -> dict:
    """Run the cases into ``out_dir/<case>/`` and compare them with the report's conclusions.

    Returns
    -------
    dict
        ``{"scenario", "cases": {name: {"overrides", "question", "runs"}}, "findings": [...]}``;
        ``runs`` is ``summary.json["runs"]`` (pos/hpos/h rms and max [m], wall time [s]).
    """
    out_dir = Path(out_dir)
    result = {"duration_s": None, "cases": {}}
    for case in cases:
        cfg = load_scenario(case.scenario, case.overrides)
        summary = run_scenario(cfg, out_dir / case.name)
        result["duration_s"] = summary["duration_s"]
        runs = summary["runs"]
        result["cases"][case.name] = {
            "scenario": f"scenarios/{case.scenario.name}",
            "overrides": list(case.overrides),
            "question": case.question,
            "runs": runs,
        }
    result["findings"] = findings(result["cases"])
    return result


def _get(cases: dict, case: str, est: str, metric: str) -> float | None:
    try:
        return float(cases[case]["runs"][est][metric])
    except KeyError:
        return None


def findings(cases: dict) -> list[dict]:
    """The report's conclusions checked against the runs: ``[{"claim", "holds", "evidence"}, ...]``.

    Missing cases or estimators leave a claim out.
    """
    out = []
    t, n, g = "ins-truth-gravity", "ins-normal-gravity", "ins-gradiometer"
    # 1. gravity-induced error negligible / gradiometers excellent (sections 5.4 d, 8)
    pt, pn, pg = (_get(cases, "perfect-imu", e, "hpos_rms_m") for e in (t, n, g))
    nt, nn = _get(cases, "nav-grade", t, "hpos_rms_m"), _get(cases, "nav-grade", n, "hpos_rms_m")
    if None not in (pt, pn, pg, nt, nn):
        out.append({
            "claim": "the gravity-induced position error is a negligible small quantity (sec. 8)",
            "holds": pn < 0.1 * nt,
            "evidence": f"1 h, horizontal rms: normal gravity alone (perfect IMU) gives {pn:.0f} m, "
                        f"{100 * pn / nt:.0f} % of the {nt:.0f} m a navigation-grade IMU gives with the true field; "
                        f"with both, {nn:.0f} m",
        })  # fmt: skip
        out.append({
            "claim": "gradiometers perform excellently on board: they remove the gravity error (sec. 5.4 d)",
            "holds": pg < 0.1 * pn,
            "evidence": f"perfect IMU: gradiometer gravity leaves {pg:.3g} m of the {pn:.0f} m horizontal rms of "
                        f"normal gravity (true field: {pt:.3g} m)",
        })  # fmt: skip
    # 2. the Z channel collects the largest errors (sec. 8)
    ht, hh = _get(cases, "nav-grade", t, "h_rms_m"), _get(cases, "nav-grade", t, "hpos_rms_m")
    if None not in (ht, hh):
        out.append({
            "claim": "the Z channel gathers the biggest errors (sec. 8)",
            "holds": ht > hh,
            "evidence": f"nav-grade IMU, true gravity: vertical rms {ht:.0f} m against horizontal {hh:.0f} m over 1 h "
                        "(the free vertical channel diverges with the time constant sqrt(R/2g) = 570 s, "
                        "not within seconds: the report's collapse is its 4.24x-per-step recursion)",
        })  # fmt: skip
    # 3. the clock-timer error dominates (sec. 5.3 a)
    c0, c1, c2 = (_get(cases, c, t, "hpos_rms_m") for c in ("nav-grade", "nav-grade-clock-1us", "nav-grade-clock-100us"))
    if None not in (c0, c1, c2):
        out.append({
            "claim": "the clock-timer error dominates; a realistic system must assume an error-free timer (sec. 5.3 a)",
            "holds": c1 > 1.5 * c0,
            "evidence": f"nav-grade IMU, true gravity, horizontal rms: {c0:.0f} m without clock error, {c1:.0f} m with "
                        f"1 us and {c2:.0f} m with 100 us interval jitter (1 us per interval accumulates to 0.6 ms in 1 h)",
        })  # fmt: skip
    # 4. Kalman filtering and height aiding stabilise the Z channel (sec. 8, recommendations)
    eb, enb = "ekf-baro", "ekf-no-baro"
    hb, hn = _get(cases, eb, "ekf-gradiometer", "h_rms_m"), _get(cases, enb, "ekf-gradiometer", "h_rms_m")
    if None not in (hb, hn):
        out.append({
            "claim": "Kalman filtering with height aiding (barometer/altimeter) stabilises the unstable Z channel (sec. 8)",
            "holds": hb < 0.01 * hn,
            "evidence": f"1 h, nav-grade IMU, gradiometer gravity, EKF: vertical rms {hb:.3g} m with baro against "
                        f"{hn:.3g} m without",
        })  # fmt: skip
    # 5. gradiometer gravity inside the filter
    bn, bg = _get(cases, eb, "ekf-normal-gravity", "hpos_rms_m"), _get(cases, eb, "ekf-gradiometer", "hpos_rms_m")
    if None not in (bn, bg):
        out.append({
            "claim": "a gradiometer-aided INS navigates better than one with a reference (normal) field (sec. 8)",
            "holds": bg < bn,
            "evidence": f"1 h, nav-grade IMU, baro-aided EKF, one fix at the start: horizontal rms {bg:.0f} m with "
                        f"gradiometer gravity (airborne preset) against {bn:.0f} m with normal gravity",
        })  # fmt: skip
    return out


def plot_modern(modern: dict, out_dir: Path) -> Path:
    """Bar chart of the horizontal and vertical rms errors of every case and estimator."""
    import numpy as np
    from matplotlib.figure import Figure

    cases = modern["cases"]
    ests = sorted({e for c in cases.values() for e in c["runs"]})
    fig = Figure(figsize=(13, 4.5), layout="tight")
    axes = fig.subplots(1, 2)
    x = np.arange(len(cases))
    w = 0.8 / max(len(ests), 1)
    for ax, metric, title in zip(axes, ("hpos_rms_m", "h_rms_m"), ("horizontal rms [m]", "vertical rms [m]")):
        for k, e in enumerate(ests):
            vals = [cases[c]["runs"].get(e, {}).get(metric, np.nan) for c in cases]
            ax.bar(x + k * w, vals, w, label=e)
        ax.set_xticks(x + 0.4 - w / 2, list(cases), rotation=15, fontsize=8)
        ax.set_yscale("log")
        ax.set_title(f"1 h runs: {title}")
        ax.grid(True, axis="y", which="both", alpha=0.3)
    axes[0].legend(fontsize=7)
    path = Path(out_dir) / "modern.png"
    write_atomic(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    return path
