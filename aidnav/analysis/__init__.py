"""Analysis of estimator results: the errors against a reference and their consistency.

Modules
-------
metrics
    Navigation errors against a reference trajectory (NED, height, attitude) and the
    ``summary.json`` figures.
consistency
    NEES/NIS and their chi-square bands, single runs and Monte Carlo.
scoring
    An estimate scored against the truth or a reference track: errors, NEES, sigmas, and the
    decimated arrays and summary figures of a bundle.
"""
