"""Studies: many runs of a scenario, or one sensor log, turned into figures (the back ends of
``aidnav montecarlo``, ``budget``, ``allan``, ``studies ...``).

A study sits above the pipeline: it varies a configuration, runs the stages
(:mod:`aidnav.pipeline`) and analyses what they give (:mod:`aidnav.analysis`). ``budget`` and
``vertical`` return a :class:`~aidnav.studies.result.StudyResult` (document and figures) that
the command writes.

Modules
-------
montecarlo
    Seeded runs of a scenario on dask.distributed and their statistics (``aidnav montecarlo``).
outages
    Position error against the length of a gap in the fixes (``aidnav studies outages``).
budget
    Error budget: the EKF's covariance split by error source (``aidnav budget``).
vertical
    The vertical channel: unaided, baro loops and the Kalman baro-bias filter, analytic and
    simulated (``aidnav studies vertical``).
gradiometer_class
    Gravity-compensation error of gradiometer classes (``aidnav studies gradiometer-class``).
allan
    Overlapping Allan deviation of a static IMU log (allantools), the IEEE Std 952 readings
    (ARW/VRW at τ = 1 s, bias instability σ_min/0.664, rate random walk at τ = 3 s on the +½
    slope), a fit of the simulated noise model, the plot and a ``[sensors.imu]`` snippet; the
    back end of ``aidnav allan``.
time_offset
    The IMU-to-GNSS time offset of a recorded drive.
result
    ``StudyResult``: a study's document and figures, written when asked.
grafarend1979
    The 1979 report's Simulation I, quantization analysis and Simulation II, each in the report's
    own procedure and corrected, plus the same questions asked of aidnav's pipeline; the back end
    of ``aidnav studies grafarend1979`` (:func:`grafarend1979.studies_grafarend1979_command`).
"""
