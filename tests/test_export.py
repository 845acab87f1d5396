"""CSV and HDF5 export: bit-exact round trips, manifest, atomic writes, and the readers' rejections."""

from __future__ import annotations

import json
import re

import h5py
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aidnav.cli import main as aidnav_main
from aidnav.errors import DataError
from aidnav.io import export
from aidnav.io.export import (
    COLUMNS,
    HDF5_DATASETS,
    read_sensor_csv,
    read_sensor_file,
    read_sensor_hdf5,
    write_sensor_csv,
    write_sensor_csvs,
    write_sensor_hdf5,
)
from aidnav.records import BaroSamples, GradiometerSamples, ImuSamples, PositionFixes, Trajectory


@pytest.fixture
def records():
    rng = np.random.default_rng(2024)
    n = 257
    t = np.cumsum(rng.uniform(0.001, 0.02, n)) + 1e5 / 3  # awkward decimals
    C = Rotation.random(n, random_state=1).as_matrix()
    truth = Trajectory(t_s=t, r_e=6.4e6 * rng.normal(size=(n, 3)), v_e=rng.normal(size=(n, 3)) * 250.0, C_eb=C)
    imu = ImuSamples(t_s=t, f_b=rng.normal(size=(n, 3)) * np.array([1e-7, 1.0, 9.8]), omega_ib_b=rng.normal(size=(n, 3)) * 1e-5)
    G = rng.normal(size=(n, 3, 3)) * 3e-6
    G[0, 0, 0] = -0.0
    grad = GradiometerSamples(t_s=t, G_m=G, mounting="body", C_bm=Rotation.random(random_state=2).as_matrix())
    baro = BaroSamples(t_s=t, h_m=3000.0 + rng.normal(size=n) / 7)
    fixes = PositionFixes(t_s=t[::10], r_e=truth.r_e[::10] + 1 / 3, sigma_n_m=np.tile([1.5, 1.5, 3.0], (len(t[::10]), 1)))
    return {"truth": truth, "imu": imu, "gradiometer": grad, "baro": baro, "fixes": fixes}


def test_round_trip_is_bit_exact(tmp_path, records):
    paths = write_sensor_csvs(tmp_path, **records)
    back = {kind: read_sensor_csv(paths[kind]) for kind in records}
    np.testing.assert_array_equal(back["imu"].f_b, records["imu"].f_b)
    np.testing.assert_array_equal(back["imu"].omega_ib_b, records["imu"].omega_ib_b)
    np.testing.assert_array_equal(back["gradiometer"].G_m, records["gradiometer"].G_m)
    assert np.signbit(back["gradiometer"].G_m[0, 0, 0])
    np.testing.assert_array_equal(back["gradiometer"].C_bm, records["gradiometer"].C_bm)
    assert back["gradiometer"].mounting == "body"
    np.testing.assert_array_equal(back["baro"].h_m, records["baro"].h_m)
    np.testing.assert_array_equal(back["fixes"].r_e, records["fixes"].r_e)
    np.testing.assert_array_equal(back["fixes"].sigma_n_m, records["fixes"].sigma_n_m)
    for kind in records:
        np.testing.assert_array_equal(back[kind].t_s, records[kind].t_s)
    np.testing.assert_array_equal(back["truth"].r_e, records["truth"].r_e)
    np.testing.assert_array_equal(back["truth"].v_e, records["truth"].v_e)
    # attitude travels as a quaternion: machine precision, not bit for bit
    assert np.max(np.abs(back["truth"].C_eb - records["truth"].C_eb)) < 1e-15


def test_headers_manifest_and_readme(tmp_path, records):
    paths = write_sensor_csvs(tmp_path, imu=records["imu"], baro=records["baro"], fixes=records["fixes"])
    header = [ln for ln in paths["imu"].read_text().splitlines() if not ln.startswith("#")][0]
    assert header == "t_s,f_x_mps2,f_y_mps2,f_z_mps2,omega_x_radps,omega_y_radps,omega_z_radps"
    assert [ln for ln in paths["baro"].read_text().splitlines() if not ln.startswith("#")][0] == "t_s,h_m"
    fixes_header = [ln for ln in paths["fixes"].read_text().splitlines() if not ln.startswith("#")][0]
    assert fixes_header == "t_s,x_e_m,y_e_m,z_e_m,sigma_n_m,sigma_e_m,sigma_d_m"
    manifest = json.loads(paths["manifest"].read_text())
    assert [f["file"] for f in manifest["files"]] == ["imu.csv", "baro.csv", "fixes.csv"]
    assert manifest["files"][0]["rows"] == len(records["imu"])
    assert [c["name"] for c in manifest["files"][1]["columns"]] == ["t_s", "h_m"]
    readme = paths["readme"].read_text()
    assert "imu.csv" in readme and "omega_z_radps" in readme and "rad/s" in readme
    assert sorted(p.name for p in tmp_path.iterdir()) == ["README.txt", "baro.csv", "fixes.csv", "imu.csv", "manifest.json"]


def test_kind_inferred_from_columns_without_metadata(tmp_path):
    p = tmp_path / "mine.csv"
    p.write_text("h_m,t_s,temperature_K\n100.5,0.0,288\n101.25,0.5,288\n")
    rec = read_sensor_csv(p)
    assert isinstance(rec, BaroSamples)
    np.testing.assert_array_equal(rec.h_m, [100.5, 101.25])


def test_failed_write_keeps_the_old_file_and_no_temporary(tmp_path, records, monkeypatch):
    path = write_sensor_csv(tmp_path / "baro.csv", records["baro"])
    before = path.read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(export.np, "savetxt", boom)
    with pytest.raises(OSError, match="disk full"):
        write_sensor_csv(path, BaroSamples(t_s=[0.0, 1.0], h_m=[1.0, 2.0]))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["baro.csv"]


def baro_file(tmp_path, body: str):
    p = tmp_path / "baro.csv"
    p.write_text("# @kind=baro\nt_s,h_m\n" + body)
    return p


def test_reader_rejects_a_missing_column(tmp_path):
    p = tmp_path / "imu.csv"
    cols = [c[0] for c in COLUMNS["imu"] if c[0] != "omega_y_radps"]
    p.write_text("# @kind=imu\n" + ",".join(cols) + "\n" + ",".join(["0"] * len(cols)) + "\n")
    with pytest.raises(DataError, match="expected a column 'omega_y_radps'"):
        read_sensor_csv(p)


def test_reader_rejects_nan_with_the_line_number(tmp_path):
    p = baro_file(tmp_path, "0,1\n1,2\n# a comment\n2,nan\n3,4\n")
    with pytest.raises(DataError, match=r"line 6: expected a finite h_m, got nan"):
        read_sensor_csv(p)


def test_reader_rejects_backwards_time_with_the_line_number(tmp_path):
    p = baro_file(tmp_path, "0,1\n1,2\n0.5,3\n")
    with pytest.raises(DataError, match=r"line 5: expected t_s > 1\.0 \(strictly increasing\), got 0\.5"):
        read_sensor_csv(p)


def test_reader_rejects_text_and_unknown_files(tmp_path):
    with pytest.raises(DataError, match=r"line 4, column h_m: expected a number, got .abc."):
        read_sensor_csv(baro_file(tmp_path, "0,1\n1,abc\n"))
    p = tmp_path / "other.csv"
    p.write_text("t_s,torque_Nm\n0,1\n")
    with pytest.raises(DataError, match="expected the columns of a"):
        read_sensor_csv(p)


def test_wrong_record_for_a_slot_is_rejected(tmp_path, records):
    with pytest.raises(DataError, match="baro: expected a BaroSamples, got ImuSamples"):
        write_sensor_csvs(tmp_path, baro=records["imu"])


# --------------------------------------------------------------------------- HDF5

def assert_same_record(a, b):
    assert type(a) is type(b)
    for name, value in vars(b).items():
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(getattr(a, name), value, err_msg=name)
            assert np.array_equal(np.signbit(getattr(a, name)), np.signbit(value)), name
        else:
            assert getattr(a, name) == value, name


def test_hdf5_round_trip_is_bit_exact_truth_included(tmp_path, records):
    path = write_sensor_hdf5(tmp_path / "sensors.h5", **records)
    for kind, record in records.items():
        assert_same_record(read_sensor_hdf5(path, kind), record)
    assert np.signbit(read_sensor_hdf5(path, "gradiometer").G_m[0, 0, 0])
    # a stabilised unit keeps its C_im; a file holding one record needs no kind
    C_im = Rotation.random(random_state=7).as_matrix()
    g = records["gradiometer"]
    stab = GradiometerSamples(t_s=g.t_s, G_m=g.G_m, mounting="stabilised", C_im=C_im)
    one = write_sensor_hdf5(tmp_path / "grad.hdf5", gradiometer=stab)
    assert_same_record(read_sensor_file(one), stab)


def test_hdf5_layout_units_and_attributes(tmp_path, records):
    path = write_sensor_hdf5(tmp_path / "s.h5", imu=records["imu"], gradiometer=records["gradiometer"], fixes=records["fixes"])
    with h5py.File(path, "r") as h5:
        assert h5.attrs["format"] == "aidnav-sensor-hdf5" and h5.attrs["version"] == export.FORMAT_VERSION
        assert sorted(h5) == ["fixes", "gradiometer", "imu"]
        assert h5["imu/f_b_mps2"].attrs["unit"] == "m/s^2" and h5["imu/f_b_mps2"].dtype == np.float64
        assert h5["imu/omega_ib_b_radps"].attrs["unit"] == "rad/s"
        assert h5["imu/t_s"].shape == (len(records["imu"]),)
        assert h5["gradiometer/G_m_per_s2"].shape == (len(records["gradiometer"]), 3, 3)
        assert h5["gradiometer"].attrs["mounting"] == "body"
        np.testing.assert_array_equal(h5["gradiometer"].attrs["C_bm"], records["gradiometer"].C_bm)
        np.testing.assert_array_equal(h5["gradiometer"].attrs["C_im"], np.eye(3))
        assert h5["fixes"].attrs["rows"] == len(records["fixes"])
        for kind in h5:
            for name, _, _, unit, description in HDF5_DATASETS[kind]:
                assert h5[kind][name].attrs["unit"] == unit and h5[kind][name].attrs["description"] == description
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]  # no temporary left behind


def test_read_sensor_file_dispatches_on_the_suffix(tmp_path, records):
    csv = write_sensor_csv(tmp_path / "baro.csv", records["baro"])
    h5 = write_sensor_hdf5(tmp_path / "all.H5", **records)
    assert_same_record(read_sensor_file(csv), records["baro"])
    assert_same_record(read_sensor_file(h5, "baro"), records["baro"])
    with pytest.raises(DataError, match=r"file suffix: expected one of \['.csv', '.h5', '.hdf5'\], got '.txt'"):
        read_sensor_file(tmp_path / "baro.txt")
    with pytest.raises(DataError, match=r"kind: expected one of the groups \['baro', 'fixes', 'gradiometer', 'imu', 'truth'\]"):
        read_sensor_hdf5(h5)


def test_failed_hdf5_write_keeps_the_old_file_and_no_temporary(tmp_path, records, monkeypatch):
    path = write_sensor_hdf5(tmp_path / "s.h5", baro=records["baro"])
    before = path.read_bytes()
    real = h5py.Group.create_dataset

    def second_fails(self, name, *args, **kwargs):
        if name != "t_s":
            raise OSError("disk full")
        return real(self, name, *args, **kwargs)

    monkeypatch.setattr(h5py.Group, "create_dataset", second_fails)
    with pytest.raises(OSError, match="disk full"):
        write_sensor_hdf5(path, baro=BaroSamples(t_s=[0.0, 1.0], h_m=[1.0, 2.0]))
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]


@pytest.fixture
def h5_file(tmp_path, records):
    return write_sensor_hdf5(tmp_path / "s.h5", **records)


def edit(path, change):
    with h5py.File(path, "r+") as h5:
        change(h5)
    return path


def test_hdf5_reader_rejects_nan_naming_dataset_row_and_column(h5_file):
    def poison(h5):
        h5["imu/f_b_mps2"][17, 2] = np.nan
        h5["gradiometer/G_m_per_s2"][4, 1, 2] = np.inf
        h5["baro/h_m"][9] = np.nan

    edit(h5_file, poison)
    with pytest.raises(DataError, match=r"s\.h5: /imu/f_b_mps2: row 17 \(0-based\), column 2: expected a finite value, got nan"):
        read_sensor_hdf5(h5_file, "imu")
    with pytest.raises(DataError, match=r"/gradiometer/G_m_per_s2: row 4 \(0-based\), column \(1, 2\): expected a finite value, got inf"):
        read_sensor_hdf5(h5_file, "gradiometer")
    with pytest.raises(DataError, match=r"/baro/h_m: row 9 \(0-based\): expected a finite value, got nan"):
        read_sensor_hdf5(h5_file, "baro")


def test_hdf5_reader_rejects_backwards_time(h5_file, records):
    t = records["fixes"].t_s
    edit(h5_file, lambda h5: h5["fixes/t_s"].__setitem__(5, t[3]))
    with pytest.raises(DataError, match=re.escape(f"/fixes/t_s: row 5 (0-based): expected t_s > {float(t[4])!r} (strictly increasing), got {float(t[3])!r}")):
        read_sensor_hdf5(h5_file, "fixes")


def test_hdf5_reader_rejects_missing_members_and_wrong_shapes(h5_file, records):
    def damage(h5):
        del h5["imu/omega_ib_b_radps"]
        del h5["baro"]
        del h5["gradiometer"].attrs["C_bm"]
        n = len(records["truth"])
        del h5["truth/v_e_mps"]
        h5["truth"].create_dataset("v_e_mps", data=np.zeros((n - 1, 3)))

    edit(h5_file, damage)
    with pytest.raises(DataError, match=r"/imu: expected a dataset 'omega_ib_b_radps', got members \['f_b_mps2', 't_s'\]"):
        read_sensor_hdf5(h5_file, "imu")
    with pytest.raises(DataError, match=r"expected a group /baro, got groups \['fixes', 'gradiometer', 'imu', 'truth'\]"):
        read_sensor_hdf5(h5_file, "baro")
    with pytest.raises(DataError, match=r"/gradiometer: expected an attribute 'C_bm'"):
        read_sensor_hdf5(h5_file, "gradiometer")
    n = len(records["truth"])
    with pytest.raises(DataError, match=rf"/truth/v_e_mps: expected shape \({n}, 3\) \(as t_s\), got \({n - 1}, 3\)"):
        read_sensor_hdf5(h5_file, "truth")


def test_hdf5_reader_rejects_foreign_files(tmp_path):
    text = tmp_path / "x.h5"
    text.write_text("t_s,h_m\n0,1\n")
    with pytest.raises(DataError, match="x.h5: expected an HDF5 file"):
        read_sensor_hdf5(text, "baro")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as h5:
        h5.create_dataset("baro/t_s", data=[0.0, 1.0])
    with pytest.raises(DataError, match="format attribute: expected 'aidnav-sensor-hdf5', got None"):
        read_sensor_hdf5(other, "baro")
    with pytest.raises(FileNotFoundError):
        read_sensor_hdf5(tmp_path / "missing.h5", "baro")


def test_simulate_hdf5_holds_the_same_numbers_as_the_csv_export(tmp_path, capsys):
    args = ["scenarios/cruise-fixes.toml", "--set", "scenario.duration_s=20"]
    assert aidnav_main(["simulate", *args, "--out", str(tmp_path / "csv")]) == 0
    assert aidnav_main(["simulate", *args, "--out", str(tmp_path / "h5"), "--format", "hdf5"]) == 0
    assert "sensors.h5" in capsys.readouterr().out
    h5 = tmp_path / "h5" / "sensors.h5"
    with h5py.File(h5, "r") as f:
        kinds = sorted(f)
    assert sorted(p.stem for p in (tmp_path / "csv").glob("*.csv")) == kinds
    for kind in kinds:
        a, b = read_sensor_file(tmp_path / "csv" / f"{kind}.csv"), read_sensor_file(h5, kind)
        if kind == "truth":  # the CSV carries the attitude as a quaternion
            np.testing.assert_allclose(a.C_eb, b.C_eb, rtol=0, atol=1e-15)
            a = Trajectory(t_s=a.t_s, r_e=a.r_e, v_e=a.v_e, C_eb=b.C_eb)
        assert_same_record(a, b)
    assert aidnav_main(["simulate", *args, "--out", str(tmp_path / "x"), "--format", "xml"]) == 2


def _velocity_and_odometer(records):
    from aidnav.records import GnssVelocity
    from aidnav.records import WheelSpeeds

    rng = np.random.default_rng(7)
    fixes = records["fixes"]
    v = GnssVelocity(fixes.t_s, rng.normal(size=(len(fixes), 3)) * 20.0 / 3, np.tile([0.02, 0.03, 0.05], (len(fixes), 1)))
    t = records["imu"].t_s[::5]
    return v, WheelSpeeds(t, rng.normal(size=len(t)) * 14.0 / 3)


@pytest.mark.parametrize("fmt", ["csv", "hdf5"])
def test_fix_velocities_and_odometer_round_trip_bit_exact(tmp_path, records, fmt):
    """A fixes file carries the receiver's velocities (six CSV columns, two HDF5 datasets) and
    an odometer file its speeds; both read back bit for bit, and a fixes file without them has none."""
    from aidnav.io.export import FIX_VELOCITY_COLUMNS, read_fix_velocity

    v, odo = _velocity_and_odometer(records)
    if fmt == "csv":
        paths = write_sensor_csvs(tmp_path, fixes=records["fixes"], odometer=odo, fix_velocity=v)
        fixes_path, odo_path = paths["fixes"], paths["odometer"]
        header = [ln for ln in fixes_path.read_text().splitlines() if not ln.startswith("#")][0].split(",")
        assert header == [c[0] for c in COLUMNS["fixes"] + FIX_VELOCITY_COLUMNS]
        manifest = json.loads(paths["manifest"].read_text())
        assert [c["name"] for c in manifest["files"][0]["columns"]][-1] == "sigma_vd_mps"
        plain = write_sensor_csv(tmp_path / "plain.csv", records["fixes"])
    else:
        fixes_path = odo_path = write_sensor_hdf5(tmp_path / "s.h5", fixes=records["fixes"], odometer=odo, fix_velocity=v)
        with h5py.File(fixes_path) as h5:
            assert h5["fixes/v_ned_mps"].attrs["unit"] == "m/s" and h5["odometer/speed_mps"].shape == (len(odo),)
        plain = write_sensor_hdf5(tmp_path / "plain.h5", fixes=records["fixes"])
    back = read_fix_velocity(fixes_path)
    for name in ("t_s", "v_n_mps", "sigma_v_n_mps"):
        np.testing.assert_array_equal(getattr(back, name), getattr(v, name))
    np.testing.assert_array_equal(read_sensor_file(fixes_path, "fixes").r_e, records["fixes"].r_e)
    w = read_sensor_file(odo_path, "odometer")
    np.testing.assert_array_equal(w.t_s, odo.t_s)
    np.testing.assert_array_equal(w.speed_mps, odo.speed_mps)
    assert read_fix_velocity(plain) is None


def test_fix_velocities_at_other_epochs_are_rejected(tmp_path, records):
    from aidnav.records import GnssVelocity

    v, _ = _velocity_and_odometer(records)
    late = GnssVelocity(v.t_s + 0.5, v.v_n_mps, v.sigma_v_n_mps)
    with pytest.raises(DataError, match=r"^fix_velocity.t_s: expected the 26 epochs of the fixes, got 26 other epochs$"):
        write_sensor_csvs(tmp_path, fixes=records["fixes"], fix_velocity=late)
