"""aidnav from Python: load a scenario, run it in memory, look at the result, write a bundle.

The calls of a notebook session::

    import aidnav
    cfg = aidnav.load("scenarios/cruise-fixes.toml", ["scenario.duration_s=600"])
    cfg = aidnav.vary(cfg, "scenario.seed=7")   # the one way to vary a scenario
    run = aidnav.run(cfg)                       # nothing written
    run.summary["runs"]["ekf-gradiometer"]["hpos_rms_m"]
    run.arrays["ekf-gradiometer"]["dr_n_m"]     # (n, 3) NED position errors [m]
    run.plot("position")                        # a matplotlib Figure: every estimator
    run.write("results/cruise-fixes")           # the bundle `aidnav run` writes

:func:`run` and ``aidnav run`` share one code path (:func:`aidnav.pipeline.execute`), so the
arrays in memory are those of the bundle, bit for bit.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np

from aidnav.errors import ConfigError
from aidnav.io.scenario import load_scenario, scenario_to_dict, vary
from aidnav.io.schema import ScenarioConfig

__all__ = ["load", "vary", "run", "Run", "PLOTS"]

PLOTS = ("track", "vertical", "position", "velocity", "attitude", "gravity", "states", "innovations")
"""What :meth:`Run.plot` draws: the figures of the run report."""


def load(path: str | Path, overrides: Iterable[str] = ()) -> ScenarioConfig:
    """Read and validate a scenario file, with ``--set`` style overrides.

    Parameters
    ----------
    path : str or Path
        The scenario TOML file.
    overrides : iterable of str
        ``dotted.key=value`` items, as ``aidnav run --set``.

    Returns
    -------
    ScenarioConfig
        The validated, frozen configuration (:func:`aidnav.io.scenario.load_scenario`).

    Raises
    ------
    ConfigError
        A missing file, bad TOML, an unknown key or an invalid value, in one line.

    Examples
    --------
    >>> import aidnav
    >>> cfg = aidnav.load("scenarios/cruise-fixes.toml", ["scenario.duration_s=120"])
    >>> cfg.scenario.duration_s, list(cfg.estimators)
    (120.0, ['ekf-normal-gravity', 'ekf-gradiometer'])
    >>> aidnav.load("scenarios/cruise-fixes.toml", ["scenario.duration_s=-1"])
    Traceback (most recent call last):
    ...
    aidnav.errors.ConfigError: scenario.duration_s: expected > 0.0, got -1
    """
    return load_scenario(path, overrides)


@dataclass(frozen=True, eq=False)
class Run:
    """The result of a run held in memory (:func:`run`).

    Attributes
    ----------
    config : ScenarioConfig
        The scenario that was run.
    summary : Mapping
        What ``summary.json`` holds: per estimator under ``runs``, its figures (RMS errors
        [m], NEES, wall time [s], ...).
    arrays : Mapping of str to Mapping of str to ndarray
        What ``arrays/<name>.npz`` holds: ``"truth"`` (what the run is scored against) and one
        entry per estimator (times ``t_s`` [s], ECEF ``r_e`` [m], NED errors ``dr_n_m`` [m],
        sigmas, NIS, ...), read-only.
    """

    config: ScenarioConfig
    summary: Mapping
    arrays: Mapping

    @property
    def estimators(self) -> list[str]:
        """The estimators' names, in the order of the scenario.

        Examples
        --------
        >>> import aidnav
        >>> run = aidnav.run("scenarios/free-inertial.toml", ["scenario.duration_s=20"])
        >>> run.estimators
        ['ins-truth-gravity', 'ins-normal-gravity', 'ins-gradiometer']
        """
        return list(self.summary["runs"])

    def plot(self, what: str = "position", estimator: str | None = None):
        """A figure of the run report, as a :class:`matplotlib.figure.Figure`.

        Parameters
        ----------
        what : str
            One of :data:`PLOTS`: ``track``, ``vertical``, ``gravity``, or ``position``,
            ``velocity``, ``attitude`` (every estimator overlaid, or one with its ±3σ), or
            ``states``, ``innovations`` (one estimator's).
        estimator : str, optional
            The estimator (required for ``states`` and ``innovations``).

        Returns
        -------
        matplotlib.figure.Figure or None
            None when the run has nothing to draw there (no covariance, no gravity products).

        Raises
        ------
        ConfigError
            An unknown figure or estimator.

        Examples
        --------
        >>> import aidnav
        >>> run = aidnav.run("scenarios/free-inertial.toml", ["scenario.duration_s=20"])
        >>> fig = run.plot("position")
        >>> [ax.get_ylabel() for ax in fig.axes]
        ['north [m]', 'east [m]', 'down [m]']
        >>> run.plot("states")
        Traceback (most recent call last):
        ...
        aidnav.errors.ConfigError: estimator: expected one of ['ins-truth-gravity', 'ins-normal-gravity', 'ins-gradiometer'] for 'states', got None
        """
        from aidnav.report import run_series
        from aidnav.report import plots

        if what not in PLOTS:
            raise ConfigError(f"what: expected one of {list(PLOTS)}, got {what!r}")
        if estimator is not None or what in ("states", "innovations"):
            if estimator not in self.summary["runs"]:
                raise ConfigError(f"estimator: expected one of {self.estimators} for {what!r}, got {estimator!r}")
        truth, runs = run_series(self.summary, scenario_to_dict(self.config), self.arrays.__getitem__)
        scored = [s for s in runs if "dr_n_m" in s.arrays]
        one = next((s for s in runs if s.name == estimator), None)
        if what in plots.QUANTITIES:
            return plots.errors_figure(one, what) if one is not None else plots.overlay_figure(scored, what)
        if what == "states":
            return plots.states_figure(one)
        if what == "innovations":
            return plots.innovations_figure(one)
        chosen = [one] if one is not None else runs
        if what == "track":
            return plots.track_figure(truth, chosen)
        if what == "vertical":
            return plots.vertical_figure(truth, [s for s in chosen if "dr_n_m" in s.arrays])
        return plots.gravity_figure(chosen)

    def write(self, out_dir: str | Path, report: bool = True) -> dict:
        """Write the results bundle ``aidnav run`` writes (``config.json``, ``arrays/``,
        ``summary.json`` and, with ``report``, the figures and ``report.html``), atomically;
        a failure leaves ``FAILED.json``.

        Returns
        -------
        dict
            The summary.

        Examples
        --------
        >>> import pathlib, tempfile, aidnav
        >>> run = aidnav.run("scenarios/free-inertial.toml", ["scenario.duration_s=20"])
        >>> with tempfile.TemporaryDirectory() as tmp:
        ...     _ = run.write(tmp, report=False)
        ...     sorted(p.name for p in pathlib.Path(tmp, "arrays").iterdir())
        ['ins-gradiometer.npz', 'ins-normal-gravity.npz', 'ins-truth-gravity.npz', 'truth.npz']
        """
        from aidnav.pipeline import write_bundle

        def replay(keep):
            for name, arrays in self.arrays.items():
                keep(name, dict(arrays))
            return dict(self.summary)

        return write_bundle(self.config, Path(out_dir), replay, report)


def _frozen(arrays: Mapping[str, np.ndarray]) -> Mapping[str, np.ndarray]:
    out = {}
    for key, a in arrays.items():
        a = np.asarray(a)
        a.setflags(write=False)
        out[key] = a
    return MappingProxyType(out)


def run(scenario: ScenarioConfig | str | Path, overrides: Iterable[str] = ()) -> Run:
    """Run a scenario in memory: the truth or the recorded data, every estimator, the summary.

    Parameters
    ----------
    scenario : ScenarioConfig, str or Path
        A configuration (:func:`load`) or a scenario file.
    overrides : iterable of str
        ``dotted.key=value`` items for a scenario file (with a configuration, vary it with
        :func:`load`'s overrides instead).

    Returns
    -------
    Run
        Its summary, arrays and figures; :meth:`Run.write` writes the bundle.

    Raises
    ------
    ConfigError, DataError
        Bad configuration or data, in one line.

    Examples
    --------
    >>> import aidnav
    >>> run = aidnav.run("scenarios/free-inertial.toml", ["scenario.duration_s=20"])
    >>> ins = run.summary["runs"]["ins-truth-gravity"]
    >>> ins["hpos_rms_m"] < 1e-3          # noise-free INS with the true gravity: the truth
    True
    >>> run.arrays["ins-truth-gravity"]["dr_n_m"].shape[1]
    3
    """
    from aidnav.pipeline import execute

    if isinstance(scenario, ScenarioConfig):
        if list(overrides):
            raise ConfigError("overrides: expected none with a configuration (give them to aidnav.load), got some")
        cfg = scenario
    else:
        cfg = load(scenario, overrides)
    arrays = {}
    summary = execute(cfg, lambda name, a: arrays.__setitem__(name, _frozen(a)))
    return Run(cfg, MappingProxyType(summary), MappingProxyType(arrays))
