r"""A gridded map of the anomalous gravitation tensor, for gradient-map matching.

The map holds the *anomalous* tensor ``A = Gamma - Gamma_normal`` (the full gravitation
tensor minus the WGS84 normal one of :class:`aidnav.gravity.NormalField`) in local
north-east-down axes at the nodes of a regular geodetic grid ``lat x lon x h``. A query
adds the normal tensor back, evaluated in closed form at the query point, so the map's
interpolation only has to carry the small, local part of the field (some 10-100 E
against the 3000 E of the normal field).

Interpolation
-------------
Each of the six components of ``A`` is a tensor-product cubic interpolating spline
(not-a-knot ends, :func:`scipy.interpolate.make_interp_spline` along each axis,
evaluated with :class:`scipy.interpolate.NdBSpline`): C² inside the map, exact at the
nodes, with an error of order ``(spacing / L)^4`` for a field of length scale ``L``
(for sources at depth ``d`` below the flight level, ``L ~ d``). The tensor is symmetric
by construction; its trace (the Laplace condition, zero in free air) is interpolated
like any other combination and comes out zero to the interpolation error, which the
tests check.

Derivative
----------
``dGamma/dr`` in ECEF, ``D[..., i, j, k] = d Gamma_ij / d r_k``, follows from the spline
derivatives in ``(lat, lon, h)`` by the chain rule through ``Gamma_e = C_en A C_ne``::

    dGamma_e/dq = C_en (dA/dq + [w_q x] A - A [w_q x]) C_ne,   q in (lat, lon, h)
    w_lat = (0, -1, 0),  w_lon = (cos lat, 0, -sin lat),  w_h = 0     (NED axes)
    d lat / dr = n^T / (M + h),  d lon / dr = e^T / ((N + h) cos lat),  d h / dr = -d^T

(``n, e, d`` the NED axes in ECEF, ``M, N`` the radii of curvature). The normal part's
derivative is the central difference of the closed-form tensor over +-5 m (relative
error about 1e-10, far under any map error).

Files
-----
:meth:`GradientMap.save` / :meth:`GradientMap.load` use ``.npz`` with the units in the
key names: ``lat_deg`` (nlat,), ``lon_deg`` (nlon,), ``h_m`` (nh,) and
``anomaly_ned_E`` (nlat, nlon, nh, 3, 3), the anomalous tensor in eotvos, NED axes.

Limits: the longitude axis must not cross the +-180 deg meridian, and the grid must not
contain a pole (the east axis is undefined there).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.interpolate import NdBSpline, make_interp_spline

from aidnav import earth, frames
from aidnav.errors import DataError, field_error
from aidnav.gravity.field import as_points
from aidnav.gravity.normal import NormalField
from aidnav.units import DEG, EOTVOS

MIN_NODES = 4
"""Fewest grid nodes per axis: a cubic spline needs four."""

NORMAL_DERIVATIVE_STEP_M = 5.0
"""Half step of the central difference of the normal tensor [m]."""

_SYM = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
"""Upper-triangle entries carried by the spline (the tensor is rebuilt symmetric)."""

_W_LAT = frames.skew(np.array([0.0, -1.0, 0.0]))
"""``C_ne dC_en/dlat`` (NED axes)."""


def _axis(name: str, values, unit: str) -> np.ndarray:
    a = np.array(values, dtype=float).ravel()
    if a.size < MIN_NODES or not np.isfinite(a).all() or (np.diff(a) <= 0).any():
        raise field_error(f"GradientMap.{name}", f"at least {MIN_NODES} finite, strictly increasing values [{unit}]", values, DataError)
    a.setflags(write=False)
    return a


class GradientMap:
    """Gridded anomalous gravitation tensor with a smooth (C²) interpolation.

    Parameters
    ----------
    lat_rad, lon_rad : (nlat,), (nlon,) array_like
        Geodetic latitude in (-pi/2, pi/2) and longitude in [-pi, pi] of the grid nodes
        [rad], WGS84, strictly increasing, at least :data:`MIN_NODES` each.
    h_m : (nh,) array_like
        Ellipsoidal heights of the grid nodes [m], strictly increasing, at least
        :data:`MIN_NODES`.
    anomaly_n : (nlat, nlon, nh, 3, 3) array_like
        Anomalous gravitation tensor (field minus WGS84 normal) at the nodes [1/s^2], NED
        axes; symmetric.

    Raises
    ------
    DataError
        Bad axes, a tensor array of the wrong shape, non-finite or not symmetric.
    """

    def __init__(self, lat_rad, lon_rad, h_m, anomaly_n):
        self.lat_rad = _axis("lat_rad", lat_rad, "rad")
        self.lon_rad = _axis("lon_rad", lon_rad, "rad")
        self.h_m = _axis("h_m", h_m, "m")
        if self.lat_rad[0] <= -math.pi / 2 or self.lat_rad[-1] >= math.pi / 2:
            raise field_error("GradientMap.lat_rad", "values inside (-pi/2, pi/2) (no pole)", (self.lat_rad[0], self.lat_rad[-1]), DataError)
        if self.lon_rad[0] < -math.pi or self.lon_rad[-1] > math.pi:
            raise field_error("GradientMap.lon_rad", "values in [-pi, pi] (no crossing of the 180 deg meridian)", (self.lon_rad[0], self.lon_rad[-1]), DataError)
        A = np.array(anomaly_n, dtype=float)
        shape = (self.lat_rad.size, self.lon_rad.size, self.h_m.size, 3, 3)
        if A.shape != shape:
            raise field_error("GradientMap.anomaly_n", f"shape {shape}", A.shape, DataError)
        if not np.isfinite(A).all():
            raise field_error("GradientMap.anomaly_n", "finite values [1/s^2]", "a non-finite value", DataError)
        asym = float(np.abs(A - np.swapaxes(A, -1, -2)).max())
        if asym > 1e-9 * max(float(np.abs(A).max()), 1e-30):
            raise field_error("GradientMap.anomaly_n", "a symmetric tensor at every node", f"asymmetry {asym:.3g} 1/s^2", DataError)
        A.setflags(write=False)
        self.anomaly_n = A
        c = np.stack([A[..., i, j] for i, j in _SYM], axis=-1)
        knots = []
        for ax, x in enumerate((self.lat_rad, self.lon_rad, self.h_m)):
            spline = make_interp_spline(x, c, k=3, axis=ax)
            c = np.moveaxis(spline.c, 0, ax)
            knots.append(spline.t)
        self._spline = NdBSpline(tuple(knots), c, 3, extrapolate=False)
        self._normal = NormalField()

    # ------------------------------------------------------------------ construction and files

    @classmethod
    def from_field(cls, field, lat_rad, lon_rad, h_m) -> GradientMap:
        """Sample ``field`` (full gravitation, normal field included) at the grid nodes.

        Parameters
        ----------
        field : aidnav.gravity.Field
            Anything with ``gradient(r_e) -> (n, 3, 3)`` [1/s^2], ECEF.
        lat_rad, lon_rad, h_m : array_like
            Grid axes [rad, rad, m] (see :class:`GradientMap`).
        """
        lat, lon, h = (np.asarray(a, dtype=float).ravel() for a in (lat_rad, lon_rad, h_m))
        L, O, H = np.meshgrid(lat, lon, h, indexing="ij")
        r = frames.geodetic_to_ecef(L.ravel(), O.ravel(), H.ravel())
        anomaly_e = np.asarray(field.gradient(r), dtype=float) - NormalField().gradient(r)
        C = frames.C_en(L.ravel(), O.ravel())
        A = np.swapaxes(C, 1, 2) @ anomaly_e @ C
        A = 0.5 * (A + np.swapaxes(A, 1, 2))
        return cls(lat, lon, h, A.reshape(L.shape + (3, 3)))

    @classmethod
    def around_track(
        cls, field, r_e, spacing_m: float, margin_m: float, *, error_sigma: float = 0.0, rng: np.random.Generator | None = None
    ) -> GradientMap:
        """Map of ``field`` over the bounding box of a track, widened by a margin.

        The grid spacing is ``spacing_m`` along the meridian, the parallel and the
        vertical (at least :data:`MIN_NODES` nodes per axis). With ``error_sigma > 0``
        an independent map error ``N(0, error_sigma^2)`` is added at every node to each
        of the five independent NED components ``nn, ne, nd, ee, ed`` (``dd = -nn - ee``,
        so the map stays trace-free): a survey's error, spatially correlated over about
        one grid spacing once interpolated.

        Parameters
        ----------
        field : aidnav.gravity.Field
            The field to map (full gravitation).
        r_e : (n, 3) array_like
            Track positions [m], ECEF.
        spacing_m : float
            Grid spacing [m], > 0.
        margin_m : float
            Distance added on every side of the track's box, horizontally and vertically [m], >= 0.
        error_sigma : float
            Node error sigma per independent component [1/s^2], >= 0.
        rng : numpy.random.Generator, optional
            Required with ``error_sigma > 0``.
        """
        if not (np.isfinite(spacing_m) and spacing_m > 0):
            raise field_error("gradient_map.spacing_m", "> 0 [m]", spacing_m)
        if not (np.isfinite(margin_m) and margin_m >= 0):
            raise field_error("gradient_map.margin_m", ">= 0 [m]", margin_m)
        if not (np.isfinite(error_sigma) and error_sigma >= 0):
            raise field_error("gradient_map.error_E", ">= 0", error_sigma)
        if error_sigma > 0 and rng is None:
            raise field_error("gradient_map.rng", "a numpy Generator to draw the map error", None)
        lat, lon, h = frames.ecef_to_geodetic(as_points(r_e))
        M, N = earth.radii_of_curvature(np.array([lat.min(), lat.max()]))
        h_top = h.max() + margin_m
        dlat = (margin_m / (M.min() + h.min()), spacing_m / (M.max() + h_top))  # margin at least, spacing at most
        cos_max = 1.0 if lat.min() < 0.0 < lat.max() else max(math.cos(lat.min()), math.cos(lat.max()))
        cos_min = min(math.cos(lat.min()), math.cos(lat.max()))
        dlon = (margin_m / ((N.min() + h.min()) * cos_min), spacing_m / ((N.max() + h_top) * cos_max))

        def axis(lo, hi, pad, step):
            n = max(MIN_NODES, int(math.ceil((hi - lo + 2.0 * pad) / step)) + 1)
            return np.linspace(lo - pad, hi + pad, n)

        grid = cls.from_field(
            field,
            axis(lat.min(), lat.max(), *dlat),
            axis(lon.min(), lon.max(), *dlon),
            axis(h.min(), h.max(), margin_m, spacing_m),
        )
        if error_sigma == 0:
            return grid
        A = np.array(grid.anomaly_n)
        e = rng.standard_normal(A.shape[:3] + (5,)) * error_sigma
        for c, (i, j) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))):
            A[..., i, j] += e[..., c]
            if i != j:
                A[..., j, i] += e[..., c]
        A[..., 2, 2] -= e[..., 0] + e[..., 3]
        return cls(grid.lat_rad, grid.lon_rad, grid.h_m, A)

    def save(self, path: str | Path) -> None:
        """Write the map as ``.npz`` (keys ``lat_deg``, ``lon_deg``, ``h_m``, ``anomaly_ned_E``)."""
        np.savez(
            Path(path),
            lat_deg=self.lat_rad / DEG,
            lon_deg=self.lon_rad / DEG,
            h_m=np.array(self.h_m),
            anomaly_ned_E=self.anomaly_n / EOTVOS,
        )

    @classmethod
    def load(cls, path: str | Path) -> GradientMap:
        """Read a map written by :meth:`save` (or by any tool using the same keys and units).

        Raises
        ------
        DataError
            Unreadable file, missing keys or invalid content (naming the file).
        """
        path = Path(path)
        keys = ("lat_deg", "lon_deg", "h_m", "anomaly_ned_E")
        try:
            with np.load(path, allow_pickle=False) as z:
                missing = [k for k in keys if k not in z.files]
                if missing:
                    raise DataError(f"{path}: expected the keys {list(keys)}, got {sorted(z.files)} (missing {missing})")
                lat, lon, h, A = (np.array(z[k], dtype=float) for k in keys)
        except (OSError, ValueError) as exc:
            if isinstance(exc, DataError):
                raise
            raise DataError(f"{path}: expected a readable .npz gradient map, got {type(exc).__name__}: {exc}") from None
        try:
            return cls(lat * DEG, lon * DEG, h, A * EOTVOS)
        except DataError as exc:
            raise DataError(f"{path}: {exc}") from None

    # ------------------------------------------------------------------ queries

    @property
    def spacing_m(self) -> float:
        """Largest horizontal node spacing [m] (at the map's mid height and the latitude
        nearest the equator): the length over which an error of the map's nodes is correlated
        once interpolated."""
        M, N = earth.radii_of_curvature(self.lat_rad)
        h = 0.5 * (self.h_m[0] + self.h_m[-1])
        d_north = float(np.max(np.diff(self.lat_rad) * (M[1:] + h)))
        d_east = float(np.max(np.diff(self.lon_rad)) * np.max((N + h) * np.cos(self.lat_rad)))
        return max(d_north, d_east)

    @property
    def extent(self) -> str:
        """The map's extent as text: latitude and longitude [deg], height [m]."""
        return (
            f"lat [{self.lat_rad[0] / DEG:.6f}, {self.lat_rad[-1] / DEG:.6f}] deg, "
            f"lon [{self.lon_rad[0] / DEG:.6f}, {self.lon_rad[-1] / DEG:.6f}] deg, "
            f"h [{self.h_m[0]:.1f}, {self.h_m[-1]:.1f}] m"
        )

    def _outside(self, q: np.ndarray) -> np.ndarray:
        lo = np.array([self.lat_rad[0], self.lon_rad[0], self.h_m[0]])
        hi = np.array([self.lat_rad[-1], self.lon_rad[-1], self.h_m[-1]])
        return ~((q >= lo) & (q <= hi)).all(axis=1)

    def contains(self, r_e) -> np.ndarray:
        """Whether each point of ``r_e`` (n, 3) [m] lies inside the map, (n,) bool."""
        return ~self._outside(np.column_stack(frames.ecef_to_geodetic(as_points(r_e))))

    def _geodetic_inside(self, r_e: np.ndarray) -> np.ndarray:
        """Geodetic ``(lat, lon, h)`` (n, 3) of ``r_e``; DataError naming the first point outside the map."""
        q = np.column_stack(frames.ecef_to_geodetic(r_e))
        out = self._outside(q)
        if out.any():
            k = int(np.argmax(out))
            raise DataError(
                f"GradientMap: expected a point inside the map ({self.extent}), got r_e[{k}] at "
                f"lat {q[k, 0] / DEG:.6f} deg, lon {q[k, 1] / DEG:.6f} deg, h {q[k, 2]:.1f} m"
            )
        return q

    def _anomaly(self, q: np.ndarray, nu=(0, 0, 0)) -> np.ndarray:
        c = self._spline(q, nu=nu)
        A = np.empty((len(q), 3, 3))
        for s, (i, j) in enumerate(_SYM):
            A[:, i, j] = A[:, j, i] = c[:, s]
        return A

    def anomaly(self, r_e) -> np.ndarray:
        """Interpolated anomalous tensor at ``r_e`` (n, 3) [m], ECEF axes, (n, 3, 3) [1/s^2]."""
        r = as_points(r_e)
        q = self._geodetic_inside(r)
        C = frames.C_en(q[:, 0], q[:, 1])
        return C @ self._anomaly(q) @ np.swapaxes(C, 1, 2)

    def gradient(self, r_e) -> np.ndarray:
        """Gravitation tensor (map anomaly plus closed-form normal) at ``r_e`` (n, 3) [m]: (n, 3, 3) [1/s^2], ECEF.

        Raises
        ------
        DataError
            A point outside the map (the message names it and the map's extent).
        """
        r = as_points(r_e)
        return self.anomaly(r) + self._normal.gradient(r)

    def gradient_and_derivative(self, r_e) -> tuple[np.ndarray, np.ndarray]:
        """Tensor and its spatial derivative at ``r_e`` (n, 3) [m], ECEF.

        Returns
        -------
        Gamma : (n, 3, 3) ndarray
            Gravitation tensor [1/s^2] (as :meth:`gradient`).
        dGamma : (n, 3, 3, 3) ndarray
            ``dGamma[:, i, j, k] = d Gamma_ij / d r_k`` [1/(s^2 m)].

        Raises
        ------
        DataError
            A point outside the map.
        """
        r = as_points(r_e)
        q = self._geodetic_inside(r)
        lat, lon, h = q[:, 0], q[:, 1], q[:, 2]
        C = frames.C_en(lat, lon)
        Ct = np.swapaxes(C, 1, 2)
        A = self._anomaly(q)
        dA = [self._anomaly(q, nu) for nu in ((1, 0, 0), (0, 1, 0), (0, 0, 1))]
        W_lon = frames.skew(np.column_stack([np.cos(lat), np.zeros_like(lat), -np.sin(lat)]))
        dA[0] = dA[0] + _W_LAT @ A - A @ _W_LAT
        dA[1] = dA[1] + W_lon @ A - A @ W_lon
        M, N = earth.radii_of_curvature(lat)
        dq_dr = np.stack([C[:, :, 0] / (M + h)[:, None], C[:, :, 1] / ((N + h) * np.cos(lat))[:, None], -C[:, :, 2]], axis=1)
        dGamma = np.einsum("qnij,nqk->nijk", np.stack([C @ d @ Ct for d in dA]), dq_dr)
        offsets = np.concatenate([np.zeros((1, 3)), NORMAL_DERIVATIVE_STEP_M * np.eye(3), -NORMAL_DERIVATIVE_STEP_M * np.eye(3)])
        G = self._normal.gradient((r[None] + offsets[:, None]).reshape(-1, 3)).reshape(7, len(r), 3, 3)
        dGamma += np.moveaxis((G[1:4] - G[4:7]) / (2.0 * NORMAL_DERIVATIVE_STEP_M), 0, -1)
        return C @ A @ Ct + G[0], dGamma

    def __repr__(self) -> str:
        return f"GradientMap({self.lat_rad.size}x{self.lon_rad.size}x{self.h_m.size} nodes, {self.extent})"
