"""Analysis of sensor logs and estimator results.

Modules
-------
allan
    Overlapping Allan deviation of a static IMU log (allantools), the IEEE Std 952 readings
    (ARW/VRW at τ = 1 s, bias instability σ_min/0.664, rate random walk at τ = 3 s on the +½
    slope), a fit of the simulated noise model, the plot and a ``[sensors.imu]`` snippet; the
    back end of ``aidnav allan``.
"""
