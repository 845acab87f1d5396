"""Analysis of sensor logs and estimator results.

Modules
-------
metrics
    Navigation errors against a reference trajectory (NED, height, attitude) and the
    ``summary.json`` figures.
consistency
    NEES/NIS and their chi-square bands, single runs and Monte Carlo.
allan
    Overlapping Allan deviation of a static IMU log (allantools), the IEEE Std 952 readings
    (ARW/VRW at τ = 1 s, bias instability σ_min/0.664, rate random walk at τ = 3 s on the +½
    slope), a fit of the simulated noise model, the plot and a ``[sensors.imu]`` snippet; the
    back end of ``aidnav allan``.
montecarlo
    Seeded runs of a scenario on dask.distributed and their statistics (``aidnav montecarlo``).
budget
    Error budget: the EKF's covariance split by error source (``aidnav budget``).
vertical
    The vertical channel: unaided, baro loops and the Kalman baro-bias filter, analytic and
    simulated (``aidnav studies vertical``).
studies
    The 1979 report's studies in report and correct modes (``aidnav studies grafarend1979``).
"""
