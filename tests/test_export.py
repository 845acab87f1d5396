"""CSV export: bit-exact round trips, manifest, atomic writes, and the reader's rejections."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from aidnav.errors import DataError
from aidnav.io import export
from aidnav.io.export import COLUMNS, read_sensor_csv, write_sensor_csv, write_sensor_csvs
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
    p.write_text("t_s,speed_mps\n0,1\n")
    with pytest.raises(DataError, match="expected the columns of a"):
        read_sensor_csv(p)


def test_wrong_record_for_a_slot_is_rejected(tmp_path, records):
    with pytest.raises(DataError, match="baro: expected a BaroSamples, got ImuSamples"):
        write_sensor_csvs(tmp_path, baro=records["imu"])
