"""Readers of user recordings: RTKLIB .pos solutions and plain IMU CSV logs, on the real car drive."""

from __future__ import annotations

import calendar
import math
from pathlib import Path

import numpy as np
import pytest

from aidnav import frames
from aidnav.errors import ConfigError, DataError
from aidnav.io.readers import ImuLogSpec, read_imu_log, read_rtklib_pos, read_text
from aidnav.units import DEG, G0

DRIVE = Path(__file__).resolve().parents[1] / "data" / "rtklibexplorer-drive-0708"
POS = DRIVE / "gnss_1934_sf.pos.gz"
IMU = DRIVE / "derived_imu_1934_gpst.csv.gz"
RAW_IMU = DRIVE / "imu_1934.csv.gz"
TAGS = DRIVE / "imu_1934.csv.tag.gz"

DRIVE_SPEC = ImuLogSpec(
    time_column="gpst_unix_s",
    accel_columns=("acc_x_g", "acc_y_g", "acc_z_g"),
    gyro_columns=("gyro_x_dps", "gyro_y_dps", "gyro_z_dps"),
    accel_unit="g",
    gyro_unit="deg/s",
    sensor_to_body_rpy_deg=(180.0, -6.79, 185.35),
)

A_WGS84, F_WGS84 = 6378137.0, 1 / 298.257223563


def ecef_oracle(lat_deg, lon_deg, h_m):
    """Closed-form WGS84 geodetic -> ECEF, independent of aidnav.frames."""
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    e2 = F_WGS84 * (2 - F_WGS84)
    N = A_WGS84 / math.sqrt(1 - e2 * math.sin(lat) ** 2)
    return np.array([(N + h_m) * math.cos(lat) * math.cos(lon), (N + h_m) * math.cos(lat) * math.sin(lon), (N * (1 - e2) + h_m) * math.sin(lat)])


def gpst(date: str, time: str) -> float:
    y, mo, d = map(int, date.split("/"))
    hh, mm, ss = time.split(":")
    return calendar.timegm((y, mo, d, int(hh), int(mm), 0, 0, 0, 0)) + float(ss)


def pos_lines() -> tuple[list[str], list[str]]:
    lines = read_text(POS).splitlines()
    return [l for l in lines if l.startswith("%")], [l for l in lines if l.strip() and not l.startswith("%")]


# ----------------------------------------------------------------------------- .pos


def test_pos_real_file_fixes_and_extras():
    fixes, info = read_rtklib_pos(POS)
    header, data = pos_lines()
    assert len(data) == 2197 and len(fixes) == 2189  # README: 2,197 epochs, 2,189 fixed
    all_fixes, all_info = read_rtklib_pos(POS, quality=None)
    assert len(all_fixes) == 2197 and set(all_info.quality) == {1.0, 2.0}
    assert (info.quality == 1).all()

    tok = data[0].split()
    assert fixes.t_s[0] == pytest.approx(gpst(tok[0], tok[1]), abs=1e-6)
    last = data[-1].split()
    assert fixes.t_s[-1] == pytest.approx(gpst(last[0], last[1]), abs=1e-6)
    assert fixes.t_s[-1] - fixes.t_s[0] == pytest.approx(549.0, abs=0.01)  # 19:34:18.5 -> 19:43:27.5
    assert np.median(np.diff(fixes.t_s)) == pytest.approx(0.25, abs=1e-6)  # 4 Hz

    lat, lon, h = map(float, tok[2:5])
    np.testing.assert_allclose(fixes.r_e[0], ecef_oracle(lat, lon, h), atol=1e-6)
    _, _, h_all = frames.ecef_to_geodetic(fixes.r_e)
    assert 1575.0 < h_all.min() < 1578.0 and 1606.0 < h_all.max() < 1609.0  # README: height 1576-1608 m

    sdn, sde, sdu = map(float, tok[7:10])
    np.testing.assert_allclose(fixes.sigma_n_m[0], [sdn, sde, sdu], rtol=1e-12)
    assert np.median(fixes.sigma_n_m) == pytest.approx(0.01, abs=0.002)  # sigma about 1 cm
    vn, ve, vu = map(float, tok[15:18])
    np.testing.assert_allclose(info.v_n_mps[0], [vn, ve, -vu])  # NED: down = -up
    assert info.has_velocity and np.hypot(info.v_n_mps[:, 0], info.v_n_mps[:, 1]).max() == pytest.approx(16.3, abs=0.1)
    assert info.n_sat[0] == float(tok[6]) and info.ratio[0] == float(tok[14]) and info.age_s[0] == float(tok[13])
    np.testing.assert_allclose(np.sqrt(np.einsum("nii->ni", info.cov_n_m2)), fixes.sigma_n_m)


def _signed_root(c):
    return np.sign(c) * np.sqrt(np.abs(c))


def _C_en(lat, lon):
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-sl * co, -so, -cl * co], [-sl * so, co, -cl * so], [cl, 0.0, -sl]])


def test_pos_xyz_and_week_tow_layouts_agree_with_llh(tmp_path):
    """The same solutions written as lat/lon/height with a full NEU covariance and as ECEF
    x/y/z with the rotated covariance and GPS week/tow time read back identically."""
    rng = np.random.default_rng(5)
    _, data = pos_lines()
    llh_lines, xyz_lines, P_ned = [], [], []
    for line in data[:40]:
        tok = line.split()
        lat, lon, h = map(float, tok[2:5])
        A = rng.normal(size=(3, 3)) * 0.02
        P_neu = A @ A.T + 1e-4 * np.eye(3)
        flip = np.diag([1.0, 1.0, -1.0])
        P_ned.append(flip @ P_neu @ flip)
        sd_neu = _signed_root([P_neu[0, 0], P_neu[1, 1], P_neu[2, 2], P_neu[0, 1], P_neu[1, 2], P_neu[2, 0]])
        v_neu = np.array(list(map(float, tok[15:18])))
        llh_lines.append(" ".join([*tok[:7], *(f"{x:.10f}" for x in sd_neu), *tok[13:]]))
        C = _C_en(math.radians(lat), math.radians(lon))
        P_e = C @ P_ned[-1] @ C.T
        sd_e = _signed_root([P_e[0, 0], P_e[1, 1], P_e[2, 2], P_e[0, 1], P_e[1, 2], P_e[2, 0]])
        v_e = C @ (flip @ v_neu)
        t = gpst(tok[0], tok[1]) - 315964800.0
        week, tow = int(t // 604800), t % 604800
        xyz_lines.append(
            " ".join([str(week), f"{tow:.3f}", *(f"{x:.4f}" for x in ecef_oracle(lat, lon, h)), *tok[5:7], *(f"{x:.10f}" for x in sd_e),
                      *tok[13:15], *(f"{x:.6f}" for x in v_e), *tok[18:]])  # fmt: skip
        )
    head_llh = "%  GPST            latitude(deg) longitude(deg) height(m) Q ns sdn(m) sde(m) sdu(m) sdne(m) sdeu(m) sdun(m) age(s) ratio vn(m/s) ve(m/s) vu(m/s) sdvn sdve sdvu sdvne sdveu sdvun"
    head_xyz = "%  GPST   x-ecef(m) y-ecef(m) z-ecef(m) Q ns sdx(m) sdy(m) sdz(m) sdxy(m) sdyz(m) sdzx(m) age(s) ratio vx(m/s) vy(m/s) vz(m/s) sdvx sdvy sdvz sdvxy sdvyz sdvzx"
    (tmp_path / "llh.pos").write_text("% program   : RTKLIB ver.demo5\n" + head_llh + "\n" + "\n".join(llh_lines) + "\n")
    (tmp_path / "xyz.pos").write_text(head_xyz + "\n" + "\n".join(xyz_lines) + "\n")
    a, ia = read_rtklib_pos(tmp_path / "llh.pos")
    b, ib = read_rtklib_pos(tmp_path / "xyz.pos")
    np.testing.assert_allclose(b.t_s, a.t_s, atol=5e-4)
    np.testing.assert_allclose(b.r_e, a.r_e, atol=1e-4)  # 0.1 mm: the 4 decimals written
    np.testing.assert_allclose(ia.cov_n_m2, np.array(P_ned), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(ib.cov_n_m2, np.array(P_ned), rtol=1e-5, atol=1e-10)
    np.testing.assert_allclose(b.sigma_n_m, a.sigma_n_m, rtol=1e-5)
    np.testing.assert_allclose(ib.v_n_mps, ia.v_n_mps, atol=2e-6)


def _write_pos(tmp_path, header: str, rows: list[str], name="bad.pos") -> Path:
    p = tmp_path / name
    p.write_text(header + "\n" + "\n".join(rows) + "\n")
    return p


@pytest.mark.parametrize(
    "case, pattern",
    [
        ("not_a_number", r"line 4, column sdn: expected a number, got 'abc'"),
        ("nan", r"line 3, column height: expected a finite number, got nan"),
        ("unsorted", r"line 4, column GPST: expected time > .* \(strictly increasing\)"),
        ("field_count", r"line 3: expected 24 fields"),
        ("missing_column", r"line 1: expected a column 'ratio'"),
        ("utc", r"line 1, column UTC: expected GPST time"),
        ("dms", r"line 1, column latitude: expected unit \(deg\)"),
        ("no_header", r"expected a '%  GPST  latitude\(deg\) \.\.\.' column header"),
        ("no_fix", r"Q: expected at least one epoch with Q in \(1,\), got statuses \[2\]"),
        ("geodetic", r"line 2: expected WGS84 ellipsoidal heights \(lat/lon/height=WGS84/ellipsoidal\), got WGS84/geodetic"),
    ],
)
def test_pos_bad_files_name_file_line_and_column(tmp_path, case, pattern):
    header, data = pos_lines()
    head, rows = header[-1], data[:5]
    if case == "not_a_number":
        tok = rows[2].split()
        tok[7] = "abc"
        rows[2] = " ".join(tok)
    elif case == "nan":
        tok = rows[1].split()
        tok[4] = "nan"
        rows[1] = " ".join(tok)
    elif case == "unsorted":
        rows[1], rows[2] = rows[2], rows[1]
    elif case == "field_count":
        rows[1] = rows[1] + " 1.0"
    elif case == "missing_column":
        head = head.replace(" ratio ", " ")
        rows = [" ".join(r.split()[:14] + r.split()[15:]) for r in rows]
    elif case == "utc":
        head = head.replace("GPST", "UTC ")
    elif case == "dms":
        head = head.replace("latitude(deg)", "latitude(d'\")")
    elif case == "no_header":
        head = "% program   : RTKLIB"
    elif case == "geodetic":
        head = "% (lat/lon/height=WGS84/geodetic,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)\n" + head
    elif case == "no_fix":
        rows = [" ".join(r.split()[:5] + ["2.0000000"] + r.split()[6:]) for r in rows]
    path = _write_pos(tmp_path, head, rows)
    with pytest.raises(DataError, match=pattern) as exc:
        read_rtklib_pos(path)
    assert str(path) in str(exc.value)


# ----------------------------------------------------------------------------- IMU logs


@pytest.fixture(scope="module")
def drive_imu():
    return read_imu_log(IMU, DRIVE_SPEC)[0]


def test_imu_at_rest_specific_force_points_up(drive_imu):
    imu = drive_imu
    assert len(imu) == 54860
    rest = (imu.t_s - imu.t_s[0] > 4.0) & (imu.t_s - imu.t_s[0] < 31.0)  # README: RTK speed < 3 cm/s
    f = imu.f_b[rest].mean(axis=0) / G0
    assert np.linalg.norm(f) == pytest.approx(1.0128, abs=0.0006)  # README: 1.0123-1.0133 g
    assert f[2] == pytest.approx(-1.0128, abs=0.001)  # down axis: specific force points up
    assert np.hypot(f[0], f[1]) < 0.025  # the mounting angles level the sensor to within 1.4 deg
    # the gyro bias keeps its size through the rotation: README (0.00, -0.05, 0.17) deg/s
    w = imu.omega_ib_b[rest].mean(axis=0) / DEG
    assert np.linalg.norm(w) == pytest.approx(np.linalg.norm([0.0, -0.05, 0.17]), abs=0.02)
    assert np.median(np.diff(imu.t_s)) == pytest.approx(0.01, abs=1e-4)  # 100 Hz


def test_imu_yaw_axis_and_forward_axis_against_the_rtk_track(drive_imu):
    """Independent oracle: the heading change of the RTK velocity over 1 s equals the body
    z (down) gyro integrated over the same second; the speed change follows the forward axis."""
    imu = drive_imu
    fixes, info = read_rtklib_pos(POS)
    v, t = info.v_n_mps, fixes.t_s
    speed = np.hypot(v[:, 0], v[:, 1])
    heading = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
    k0 = np.arange(0, len(t) - 4, 4)
    k1 = k0 + 4
    moving = (speed[k0] > 3.0) & (speed[k1] > 3.0) & (t[k1] - t[k0] < 1.01)
    assert moving.sum() > 300
    dt = np.diff(imu.t_s)[:, None]
    angle = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (imu.omega_ib_b[1:] + imu.omega_ib_b[:-1]) * dt, axis=0)])
    dv = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (imu.f_b[1:] + imu.f_b[:-1]) * dt, axis=0)])

    def over(series):
        return np.interp(t[k1], imu.t_s, series) - np.interp(t[k0], imu.t_s, series)

    d_heading = (heading[k1] - heading[k0])[moving]
    d_yaw = over(angle[:, 2])[moving]
    assert np.corrcoef(d_heading, d_yaw)[0, 1] > 0.99
    slope = np.polyfit(d_heading, d_yaw, 1)[0]
    assert slope == pytest.approx(1.0, abs=0.02)  # gyro scale and pitch/roll of a car: < 2 %
    for ax in (0, 1):  # roll and pitch rates do not follow the heading
        assert abs(np.corrcoef(d_heading, over(angle[:, ax])[moving])[0, 1]) < 0.3
    d_speed = (speed[k1] - speed[k0])[moving]
    d_fwd = over(dv[:, 0])[moving]
    assert np.corrcoef(d_speed, d_fwd)[0, 1] > 0.8  # hills add g sin(pitch) to the forward axis
    assert np.polyfit(d_speed, d_fwd, 1)[0] == pytest.approx(1.0, abs=0.15)


def test_raw_headerless_log_with_a_counter(drive_imu):
    """The raw upstream log (no header, ms counter) gives the same samples; the derived GPST
    column is the README's linear fit of the counter with clock scale 1 + 1.3e-5."""
    spec = ImuLogSpec(
        time_column="counter",
        accel_columns=("ax", "ay", "az"),
        gyro_columns=("gx", "gy", "gz"),
        accel_unit="g",
        gyro_unit="deg/s",
        time_unit="count",
        seconds_per_count=1e-3,
        column_names=("ax", "ay", "az", "gx", "gy", "gz", "counter"),
        sensor_to_body_rpy_deg=(180.0, -6.79, 185.35),
    )
    raw, _ = read_imu_log(RAW_IMU, spec)
    np.testing.assert_array_equal(raw.f_b, drive_imu.f_b)
    np.testing.assert_array_equal(raw.omega_ib_b, drive_imu.omega_ib_b)
    b, a = np.polyfit(raw.t_s - raw.t_s[0], drive_imu.t_s - drive_imu.t_s[0], 1)
    assert b - 1.0 == pytest.approx(1.3e-5, abs=0.1e-5)
    assert np.std(drive_imu.t_s - drive_imu.t_s[0] - (a + b * (raw.t_s - raw.t_s[0]))) < 1e-4


def test_rotation_convention_and_units(tmp_path):
    """Yaw +90 deg turns the sensor x axis onto the sensor y direction: body forward = sensor y."""
    p = tmp_path / "imu.csv"
    p.write_text("# two samples\nt_ms,ax_mps2,ay_mps2,az_mps2,gx_radps,gy_radps,gz_radps\n0,0,2,0,0,0,0.5\n10,0,2,0,0.1,0,0.5\n")
    spec = ImuLogSpec("t_ms", ("ax_mps2", "ay_mps2", "az_mps2"), ("gx_radps", "gy_radps", "gz_radps"),
                      time_unit="ms", time_offset_s=100.0, sensor_to_body_rpy_deg=(0.0, 0.0, 90.0))  # fmt: skip
    imu, _ = read_imu_log(p, spec)
    np.testing.assert_allclose(imu.t_s, [100.0, 100.01])
    np.testing.assert_allclose(imu.f_b, [[2.0, 0, 0], [2.0, 0, 0]], atol=1e-15)
    np.testing.assert_allclose(imu.omega_ib_b[1], [0.0, -0.1, 0.5], atol=1e-15)  # sensor x = body -y
    # roll 180: sensor z up becomes body z down
    spec_r = ImuLogSpec("t_ms", spec.accel_columns, spec.gyro_columns, time_unit="ms", sensor_to_body_rpy_deg=(180.0, 0.0, 0.0))
    np.testing.assert_allclose(read_imu_log(p, spec_r)[0].omega_ib_b[0], [0.0, 0.0, -0.5], atol=1e-15)


def _small_log(tmp_path, edit) -> Path:
    lines = read_text(IMU).splitlines()[:40]
    edit(lines)
    p = tmp_path / "bad_imu.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def _set(lines, row, col, value):
    f = lines[row].split(",")
    f[col] = value
    lines[row] = ",".join(f)


@pytest.mark.parametrize(
    "edit, spec_change, pattern",
    [
        (lambda l: _set(l, 10, 3, "nan"), {}, r"line 11, column acc_z_g: expected a finite number, got nan"),
        (lambda l: _set(l, 7, 5, "x1"), {}, r"line 8, column gyro_y_dps: expected a number, got 'x1'"),
        (lambda l: l.__setitem__(5, l[5] + ",3"), {}, r"line 6: expected 8 fields"),
        (lambda l: l.__setitem__(0, l[0].replace("gyro_z_dps", "gyro_z")), {}, r"line 1: expected a column 'gyro_z_dps' \(gyro\)"),
        (lambda l: None, {"accel_unit": "m/s^2"}, r"line 1, column acc_x_g: expected unit 'm/s\^2' \(the spec\), got a column name declaring 'g'"),
        (lambda l: l.__setitem__(0, l[0].replace("gyro_x_dps", "gyro_x_dps[furlong/s]")), {"gyro_columns": ("gyro_x_dps[furlong/s]", "gyro_y_dps", "gyro_z_dps")},
         r"column gyro_x_dps\[furlong/s\]: expected unit 'deg/s' \(the spec\), got a column name declaring 'furlong/s'"),  # fmt: skip
        (lambda l: l.__setitem__(slice(12, 14), [l[13], l[12]]), {}, r"line 14, column gpst_unix_s: expected time > .*strictly increasing"),
        (lambda l: l.__delitem__(slice(20, 26)), {}, r"line 21, column gpst_unix_s: expected a step <= .* \(5.0 mean steps\), got a gap of 0\.0(7|699)"),
        (lambda l: l.__delitem__(slice(20, 23)), {"max_gap_factor": 3.0}, r"line 21, column gpst_unix_s: expected a step <= .* \(3.0 mean steps\)"),
    ],
)
def test_imu_bad_files_name_file_line_and_column(tmp_path, edit, spec_change, pattern):
    path = _small_log(tmp_path, edit)
    spec = ImuLogSpec(**{**{f: getattr(DRIVE_SPEC, f) for f in DRIVE_SPEC.__dataclass_fields__}, **spec_change})
    with pytest.raises(DataError, match=pattern) as exc:
        read_imu_log(path, spec)
    assert str(path) in str(exc.value)


def test_a_gap_below_the_factor_is_accepted(tmp_path):
    path = _small_log(tmp_path, lambda l: l.__delitem__(slice(20, 23)))  # a 0.04 s step, 4 median steps
    assert len(read_imu_log(path, DRIVE_SPEC)[0]) == 36


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"accel_unit": "ft/s^2"}, "accel_unit"),
        ({"gyro_unit": "rpm"}, "gyro_unit"),
        ({"time_unit": "min"}, "time_unit"),
        ({"time_unit": "count"}, "seconds_per_count"),
        ({"seconds_per_count": 1e-3}, "seconds_per_count"),
        ({"accel_columns": ("a", "b")}, "accel_columns"),
        ({"sensor_to_body_rpy_deg": (0.0, float("nan"), 0.0)}, "sensor_to_body_rpy_deg"),
        ({"max_gap_factor": 1.0}, "max_gap_factor"),
        ({"column_names": ("t", "x")}, "column_names"),
    ],
)
def test_spec_rejects_bad_declarations(kwargs, field):
    base = {"time_column": "t", "accel_columns": ("ax", "ay", "az"), "gyro_columns": ("gx", "gy", "gz")}
    with pytest.raises(ConfigError, match=field):
        ImuLogSpec(**{**base, **kwargs})


def test_spec_from_a_toml_table():
    spec = ImuLogSpec(**{"time_column": "t", "accel_columns": ["ax", "ay", "az"], "gyro_columns": ["gx", "gy", "gz"],
                         "sensor_to_body_rpy_deg": [180, -6.79, 185.35]})  # fmt: skip
    assert spec.accel_columns == ("ax", "ay", "az") and spec.sensor_to_body_rpy_deg == (180, -6.79, 185.35)
    np.testing.assert_allclose(spec.C_sb @ spec.C_sb.T, np.eye(3), atol=1e-15)


# ----------------------------------------------------------------------------- time tags, counters, partial lines

RAW_SPEC = dict(
    accel_columns=("ax", "ay", "az"), gyro_columns=("gx", "gy", "gz"), accel_unit="g", gyro_unit="deg/s",
    column_names=("ax", "ay", "az", "gx", "gy", "gz", "counter"), sensor_to_body_rpy_deg=(180.0, -6.79, 185.35),
)  # fmt: skip


def test_rtklib_tags_put_the_raw_counter_on_gpst(drive_imu):
    """The tag file of the raw log gives its start 2025-07-08 19:34:21.854 GPST; the counter
    fitted to the tags' write times reproduces the derived GPST column (written to 0.1 ms)."""
    from aidnav.io.readers import read_rtklib_tag

    t0, elapsed, pos = read_rtklib_tag(TAGS)
    assert t0 == pytest.approx(gpst("2025/07/08", "19:34:21.854"), abs=1e-6)
    assert int(pos[-1]) == 2530622 and len(RAW_IMU.read_bytes()) > 0  # README: CRLF count of the original
    spec = ImuLogSpec(time_column="counter", time_unit="count", seconds_per_count=1e-3, tag_file=TAGS, **RAW_SPEC)
    imu, info = read_imu_log(RAW_IMU, spec)
    assert info.time_source == "column fitted to tags" and info.skipped_lines == ()
    assert np.abs(imu.t_s - drive_imu.t_s).max() < 6e-5
    assert 0.5e-3 < info.tag_residual_s < 1.5e-3  # README: residual sigma 1.0 ms
    assert info.mean_rate_hz == pytest.approx(100.0, abs=0.01)
    # without the counter every line takes its write time: late by the logging, jittered by ms
    tags_only, info2 = read_imu_log(RAW_IMU, ImuLogSpec(time_column=None, tag_file=TAGS, **RAW_SPEC))
    assert info2.time_source == "tags"
    assert np.abs(tags_only.t_s - imu.t_s).max() < 0.02 and abs(np.mean(tags_only.t_s - imu.t_s)) < 1e-3


def test_a_counter_with_an_epoch_of_any_magnitude(drive_imu):
    """``time_origin_s`` anchors a ms counter since power-up on GPST (1.75e9 s): the times are
    the counter's to float64 resolution."""
    spec = ImuLogSpec(time_column="counter", time_unit="count", seconds_per_count=1e-3, time_origin_s=1752003000.0, time_offset_s=-0.25, **RAW_SPEC)
    imu, _ = read_imu_log(RAW_IMU, spec)
    counter = np.loadtxt(read_text(RAW_IMU).splitlines()[:3], delimiter=",")[:, 6]
    np.testing.assert_allclose(imu.t_s[:3], 1752003000.0 - 0.25 + 1e-3 * counter, rtol=0, atol=5e-7)


def test_a_partial_first_and_last_line_are_skipped_and_reported(tmp_path):
    lines = read_text(RAW_IMU).splitlines()[:50]
    p = tmp_path / "cut.csv"
    p.write_text("\n".join([lines[0][8:], *lines[1:-1], lines[-1][:11]]) + "\n")  # cut inside the first and last lines
    spec = ImuLogSpec(time_column="counter", time_unit="count", seconds_per_count=1e-3, **RAW_SPEC)
    imu, info = read_imu_log(p, spec)
    assert len(imu) == 48 and info.skipped_lines == (1, 50)
    # a bad line in the middle is still an error naming it
    p.write_text("\n".join([*lines[:20], lines[20][:11], *lines[21:]]) + "\n")
    with pytest.raises(DataError, match=r"line 21: expected 7 fields"):
        read_imu_log(p, spec)


def test_the_spec_checks_time_origin_and_tags():
    base = {"accel_columns": ("ax", "ay", "az"), "gyro_columns": ("gx", "gy", "gz")}
    with pytest.raises(ConfigError, match="time_column"):
        ImuLogSpec(time_column=None, **base)
    with pytest.raises(ConfigError, match="time_origin_s"):
        ImuLogSpec(time_column="t", tag_file="x.tag", time_origin_s=1.0, **base)


# ----------------------------------------------------------------------------- arrays


def test_numpy_and_hdf5_arrays_read_as_the_csv_log(tmp_path, drive_imu):
    """The drive's IMU columns stored as .npz keys, a .npy table and 2-D HDF5 datasets give the CSV's samples."""
    import h5py

    from aidnav.io.readers import read_imu_arrays

    lines = read_text(IMU).splitlines()
    names = lines[0].split(",")
    table = np.loadtxt(lines[1:], delimiter=",")
    np.savez(tmp_path / "imu.npz", **{n: table[:, k] for k, n in enumerate(names)})
    np.save(tmp_path / "imu.npy", table)
    with h5py.File(tmp_path / "imu.h5", "w") as fh:
        fh["imu/t"] = table[:, 0]
        fh["imu/acc_g"] = table[:, 1:4]
        fh["imu/gyro_dps"] = table[:, 4:7]
    spec_npz = DRIVE_SPEC
    spec_npy = ImuLogSpec(**{**{f: getattr(DRIVE_SPEC, f) for f in DRIVE_SPEC.__dataclass_fields__}, "column_names": tuple(names)})
    spec_h5 = ImuLogSpec("imu/t", ("imu/acc_g[0]", "imu/acc_g[1]", "imu/acc_g[2]"), ("imu/gyro_dps[0]", "imu/gyro_dps[1]", "imu/gyro_dps[2]"),
                         accel_unit="g", gyro_unit="deg/s", sensor_to_body_rpy_deg=(180.0, -6.79, 185.35))  # fmt: skip
    for name, spec in (("imu.npz", spec_npz), ("imu.npy", spec_npy), ("imu.h5", spec_h5)):
        imu, info = read_imu_arrays(tmp_path / name, spec)
        np.testing.assert_array_equal(imu.t_s, drive_imu.t_s)
        np.testing.assert_array_equal(imu.f_b, drive_imu.f_b)
        np.testing.assert_array_equal(imu.omega_ib_b, drive_imu.omega_ib_b)
    with pytest.raises(DataError, match=r"imu\.h5: expected an array 'imu/accel'"):
        read_imu_arrays(tmp_path / "imu.h5", ImuLogSpec("imu/t", ("imu/accel[0]", "imu/acc_g[1]", "imu/acc_g[2]"), spec_h5.gyro_columns))
    with pytest.raises(DataError, match=r"imu/acc_g\[3\]: expected a 2-D array with a column 3"):
        read_imu_arrays(tmp_path / "imu.h5", ImuLogSpec("imu/t", ("imu/acc_g[3]", "imu/acc_g[1]", "imu/acc_g[2]"), spec_h5.gyro_columns))


def test_fixes_from_arrays_in_either_frame(tmp_path):
    from aidnav.io.readers import read_fix_arrays

    fixes, _ = read_rtklib_pos(POS)
    lat, lon, h = frames.ecef_to_geodetic(fixes.r_e)
    np.savez(tmp_path / "fixes.npz", t=fixes.t_s, lat=lat / DEG, lon=lon / DEG, h=h, xyz=fixes.r_e, sig=fixes.sigma_n_m)
    llh = read_fix_arrays(tmp_path / "fixes.npz", "t", ("lat", "lon", "h"), "llh-deg", ("sig[0]", "sig[1]", "sig[2]"))
    xyz = read_fix_arrays(tmp_path / "fixes.npz", "t", ("xyz[0]", "xyz[1]", "xyz[2]"), "ecef-m", sigma_m=0.05)
    np.testing.assert_allclose(llh.r_e, fixes.r_e, rtol=0, atol=1e-6)
    np.testing.assert_array_equal(xyz.r_e, fixes.r_e)
    np.testing.assert_array_equal(llh.sigma_n_m, fixes.sigma_n_m)
    assert (xyz.sigma_n_m == 0.05).all()
    with pytest.raises(DataError, match="sigma_columns or sigma_m"):
        read_fix_arrays(tmp_path / "fixes.npz", "t", ("lat", "lon", "h"), "llh-deg")


def test_a_reference_track_from_a_checked_in_hdf5_sample_is_the_rtklib_track():
    """tests/data/arrays/drive-reference.h5 (the drive's first 60 RTK epochs as HDF5 datasets) reads as the .pos file does."""
    from aidnav.io.recorded import _reference_track
    from aidnav.io.schema_data import ReferenceDataConfig

    sample = Path(__file__).resolve().parent / "data" / "arrays" / "drive-reference.h5"
    arrays = ReferenceDataConfig(file=str(sample), format="arrays", time_column="ref/t", position_columns=["ref/llh[0]", "ref/llh[1]", "ref/llh[2]"],
                                 velocity_columns=["ref/v_ned[0]", "ref/v_ned[1]", "ref/v_ned[2]"])  # fmt: skip
    t, r_e, v_e, C_eb = _reference_track(arrays, sample.parent)
    t_pos, r_pos, v_pos, _ = _reference_track(ReferenceDataConfig(file=str(POS), format="rtklib-pos"), POS.parent)
    assert C_eb is None and len(t) == 60
    np.testing.assert_array_equal(t, t_pos[:60])
    np.testing.assert_allclose(r_e, r_pos[:60], rtol=0, atol=1e-6)  # through latitude/longitude/height and back
    np.testing.assert_allclose(v_e, v_pos[:60], rtol=0, atol=1e-12)
