"""Recordings from other rigs: `.mat` files of any layout (MATLAB v5 and v7.3/HDF5, structs,
unnamed vectors), channels of CSV, WAV and 2-D arrays, fs and rpm from named variables, given
values that contradict the file, and a fuzz test of untrusted files through the CLI.

The loader tests build their files with numpy/scipy/h5py in tmp_path from synthetic tones: no
simulator, no analysis. The fuzz test's files are refused at load or by the diagnosis's input
checks, before any analysis.
"""

import io
import json
import struct
import wave
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
import scipy.io.wavfile
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bearing_jax.cli import main
from bearing_jax.data import MAX_SAMPLES, RecordingError, load_recording

CWRU_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cwru"
N = 4096


def _tone(n: int = N, scale: float = 1.0) -> np.ndarray:
    k = np.arange(n)
    return scale * (np.sin(0.05 * k) + 0.1 * np.cos(0.71 * k))


def _mfpt(path: Path, signal=None) -> Path:
    """An MFPT-like file: one struct `bearing` with gs (signal, g), sr (Hz), rate (shaft Hz),
    load."""
    gs = _tone() if signal is None else signal
    bearing = {"gs": gs[:, None], "sr": 97656.0, "rate": 25.0, "load": 270.0}
    scipy.io.savemat(path, {"bearing": bearing})
    return path


def _matlab_class(obj, name: str) -> None:
    obj.attrs["MATLAB_class"] = np.bytes_(name)


def _v73(path: Path, signal: np.ndarray, **scalars) -> Path:
    """A MATLAB v7.3-like file: the 512-byte MATLAB header, a struct `rec` (an HDF5 group)
    holding `signal` (stored transposed, as MATLAB does) and `scalars`, a char array and a
    cell (object references)."""
    with h5py.File(path, "w", userblock_size=512) as f:
        group = f.create_group("rec")
        _matlab_class(group, "struct")
        data = group.create_dataset("data", data=np.asarray(signal).T)
        _matlab_class(data, "double")
        for name, value in scalars.items():
            _matlab_class(group.create_dataset(name, data=np.array([[value]])), "double")
        text = f.create_dataset("operator", data=np.array([[104], [105]], dtype=np.uint16))
        _matlab_class(text, "char")
        refs = f.create_dataset("notes", (1, 1), dtype=h5py.ref_dtype)
        refs[0, 0] = text.ref
        _matlab_class(refs, "cell")
    with open(path, "r+b") as f:
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(116) + b"\0" * 8 + b"\x00\x02IM")
    return path


# ---------------------------------------------------------------- .mat of any layout


def test_mfpt_struct_fields(tmp_path):
    path = _mfpt(tmp_path / "baseline_1.mat")
    rec = load_recording(path)
    np.testing.assert_array_equal(rec.signal, _tone())
    assert rec.fs == 97656.0 and rec.rpm is None and rec.record is None
    assert rec.info["variable"] == "bearing.gs" and rec.info["fs_source"] == "variable bearing.sr"
    assert rec.info["numbers"] == {
        "bearing.sr": 97656.0,
        "bearing.rate": 25.0,
        "bearing.load": 270.0,
    }
    # "rate" is not read on its own (it could be a sample rate): named, it is the shaft rate.
    rec = load_recording(path, variable="bearing.gs", shaft_hz_variable="bearing.rate")
    assert rec.rpm == 1500.0 and rec.info["rpm_source"] == "variable bearing.rate (Hz x 60)"
    assert load_recording(path, rpm_variable="bearing.load").rpm == 270.0
    assert load_recording(path, fs_variable="bearing.load").fs == 270.0


def test_mat_variable_errors_list_the_variables(tmp_path):
    path = _mfpt(tmp_path / "mfpt.mat")
    listing = r"bearing\.gs \(4096x1 float64\), bearing\.sr \(1x1 float64 = 97656\)"
    with pytest.raises(RecordingError, match=rf"mfpt\.mat: variable 'gs' not found.*{listing}"):
        load_recording(path, variable="gs")
    with pytest.raises(RecordingError, match="shaft rate variable 'bearing.speed' not found"):
        load_recording(path, shaft_hz_variable="bearing.speed")
    with pytest.raises(RecordingError, match="'bearing.gs' must be a single real number"):
        load_recording(path, fs_variable="bearing.gs")
    with pytest.raises(RecordingError, match="bearing.sr .* is one channel"):
        load_recording(path, variable="bearing.sr", channel=1)
    with pytest.raises(RecordingError, match="rpm_variable or shaft_hz_variable, not both"):
        load_recording(path, rpm_variable="bearing.load", shaft_hz_variable="bearing.rate")


def test_mat_single_unnamed_vector_and_ambiguity(tmp_path):
    # Another rig: one vector, any name, no sample rate: fs= is needed, and the message says so.
    path = tmp_path / "rig.mat"
    scipy.io.savemat(path, {"x1": _tone(), "gain": 2.0, "note": "run 3"})
    with pytest.raises(RecordingError, match=r"no sample rate.*x1 \(1x4096 float64\).*note"):
        load_recording(path)
    rec = load_recording(path, fs=25600.0, rpm=1200.0)
    np.testing.assert_array_equal(rec.signal, _tone())
    assert rec.info["fs_source"] == "given" and rec.info["rpm_source"] == "given"
    assert rec.warnings == ()

    two = tmp_path / "two.mat"
    scipy.io.savemat(two, {"a": _tone(), "b": _tone(5000), "Fs": 1000.0, "RPM": 600.0})
    with pytest.raises(
        RecordingError, match=r"2 numeric arrays.*variable=.*a \(1x4096.*b \(1x5000"
    ):
        load_recording(two)
    rec = load_recording(two, variable="b")
    assert rec.signal.size == 5000 and rec.fs == 1000.0 and rec.rpm == 600.0  # any case


def test_mat_cells_text_and_objects_are_listed_never_read(tmp_path):
    # scipy.io's MATLAB readers hold no pickle: cells load as arrays of arrays, and are listed.
    path = tmp_path / "cells.mat"
    cell = np.empty((1, 2), dtype=object)
    cell[0, 0], cell[0, 1] = _tone(), "label"
    scipy.io.savemat(path, {"c": cell, "x": _tone(), "ok": True, "z": _tone() * 1j, "fs": 1e3})
    rec = load_recording(path)
    assert rec.info["variable"] == "x" and rec.fs == 1000.0
    with pytest.raises(RecordingError, match=r"'c' is 1x2 cell, not real numbers.*z \(1x4096"):
        load_recording(path, variable="c")
    with pytest.raises(RecordingError, match="'z' is 1x4096 complex, not real numbers"):
        load_recording(path, variable="z")


def test_long_variable_listings_are_cut(tmp_path):
    path = tmp_path / "many.npz"
    np.savez(path, **{f"v{i:03d}": _tone(100) for i in range(100)})
    with pytest.raises(
        RecordingError, match=r"100 numeric arrays.*v023 \(100 float64\), and 76 more\)$"
    ):
        load_recording(path)


def test_mat_sample_rate_names_must_be_unambiguous(tmp_path):
    path = tmp_path / "rig.mat"
    scipy.io.savemat(
        path, {"run": {"x": _tone(), "fs": 5000.0}, "ref": {"y": _tone(10), "fs": 8000.0}}
    )
    assert load_recording(path).fs == 5000.0  # the signal's own struct first
    other = tmp_path / "other.mat"
    scipy.io.savemat(other, {"x": _tone(), "meta": {"fs": 5000.0}, "cal": {"sr": 8000.0}})
    with pytest.raises(RecordingError, match=r"several sample rate variables.*fs_variable="):
        load_recording(other)
    assert load_recording(other, fs_variable="cal.sr").fs == 8000.0
    assert load_recording(other, fs=1000.0).fs == 1000.0


def test_mat_v73_hdf5(tmp_path):
    two = np.stack([_tone(), -2.0 * _tone()], axis=1)  # MATLAB shape 4096x2
    path = _v73(tmp_path / "run.mat", two, Fs=51200.0, shaft_hz=29.5)
    with pytest.raises(RecordingError) as caught:
        load_recording(path)
    message = str(caught.value)
    assert "rec.data (4096x2) holds 2 channels" in message and "index 0-1" in message
    rec = load_recording(path, channel="1")
    np.testing.assert_array_equal(rec.signal, -2.0 * _tone())
    assert rec.channel == "1" and rec.fs == 51200.0 and rec.rpm == pytest.approx(1770.0)
    assert rec.describe() | {"file": ""} == {
        "file": "",
        "record": None,
        "variable": "rec.data",
        "channel": "1",
        "fs": 51200.0,
        "fs_source": "variable rec.Fs",
        "rpm": pytest.approx(1770.0),
        "rpm_source": "variable rec.shaft_hz (Hz x 60)",
        "units": "unknown",
        "samples": N,
    }
    with pytest.raises(RecordingError, match=r"'operator' is 1x2 char, not real numbers.*notes"):
        load_recording(path, variable="operator")
    cut = tmp_path / "cut.mat"
    cut.write_bytes(path.read_bytes()[:300])  # the MATLAB header, no HDF5 signature left
    with pytest.raises(RecordingError, match=r"cut\.mat: a MATLAB v7.3 header without HDF5"):
        load_recording(cut)
    cut.write_bytes(path.read_bytes()[:3000])
    with pytest.raises(RecordingError, match=r"cut\.mat: cannot read: corrupted MATLAB v7.3"):
        load_recording(cut)


def test_mat_v73_huge_dataset_refused_unread(tmp_path):
    path = tmp_path / "huge.mat"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", shape=(1, 2 * MAX_SAMPLES), dtype="f8", chunks=(1, 1024))
    with pytest.raises(RecordingError, match=r"huge\.mat: x declares .* more than"):
        load_recording(path, fs=1.0)


def test_mat_v73_links_and_external_data_are_not_followed(tmp_path):
    secret = tmp_path / "secret.bin"
    secret.write_bytes(np.arange(N, dtype="<f8").tobytes())
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["y"] = _tone()
    path = tmp_path / "links.mat"
    with h5py.File(path, "w") as f:
        f.create_dataset("ext", shape=(N,), dtype="<f8", external=[(str(secret), 0, 8 * N)])
        f["outside"] = h5py.ExternalLink(str(other), "/y")
        f["alias"] = h5py.SoftLink("/ext")
        loop = f.create_group("loop")
        for i in range(20):
            loop[f"again{i}"] = loop  # hard links in a cycle: 20^8 paths, walked up to a bound
    with pytest.raises(RecordingError) as caught:
        load_recording(path, fs=1.0)
    assert "more than 2000 HDF5 objects" in str(caught.value)
    with h5py.File(path, "a") as f:
        del f["loop"]
    with pytest.raises(RecordingError) as caught:
        load_recording(path, fs=1.0)
    message = str(caught.value)
    assert "no numeric arrays" in message
    assert "alias (link), ext (data stored outside the file), outside (link)" in message


@pytest.mark.parametrize("orientation", ["rows", "columns"])
def test_2d_array_channels(tmp_path, orientation):
    three = np.stack([_tone(), 2 * _tone(), 3 * _tone()], axis=1)
    array = three if orientation == "columns" else three.T
    path = tmp_path / "three.npz"
    np.savez(path, signal=array, fs=10000.0)
    with pytest.raises(RecordingError, match="holds 3 channels: pass channel= an index 0-2"):
        load_recording(path)
    for channel in (2, "2"):
        np.testing.assert_array_equal(load_recording(path, channel=channel).signal, three[:, 2])
    with pytest.raises(RecordingError, match="channel 3 is not an index 0-2 of the 3 channels"):
        load_recording(path, channel=3)
    square = tmp_path / "square.mat"
    scipy.io.savemat(square, {"x": np.ones((100, 100))})
    with pytest.raises(RecordingError, match="cannot tell the time axis of a square array"):
        load_recording(square, fs=1.0, channel=0)


def test_npz_object_array_in_any_layout_is_not_unpickled(tmp_path):
    # np.load(allow_pickle=False) refuses object members before anything is unpickled.
    path = tmp_path / "obj.npz"
    np.savez(path, x=_tone(), meta=np.array([{"a": 1}], dtype=object), fs=1.0)
    with pytest.raises(RecordingError, match="'meta' is an object array"):
        load_recording(path)


def test_npz_huge_declared_shape_refused_unread(tmp_path):
    path = tmp_path / "huge.npz"
    header = {"descr": "<f8", "fortran_order": False, "shape": (10**12,)}
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("signal.npy", buffer.getvalue() + b"\0" * 800)
        archive.writestr("fs.npy", _npy(np.float64(1000.0)))
    with pytest.raises(RecordingError, match=r"huge\.npz: 'signal' declares 1000000000000"):
        load_recording(path)
    short = tmp_path / "short.npz"
    header["shape"] = (1000,)
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, header)
    with zipfile.ZipFile(short, "w") as archive:
        archive.writestr("signal.npy", buffer.getvalue() + b"\0" * 800)
    with pytest.raises(RecordingError, match=r"8000 bytes\) but the archive holds 800"):
        load_recording(short)


def _npy(array) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


def test_mat_v5_huge_declared_dims_refused_unread(tmp_path):
    path = tmp_path / "dims.mat"
    scipy.io.savemat(path, {"data": _tone(100)})
    raw = bytearray(path.read_bytes())
    assert struct.unpack("<2i", raw[160:168]) == (1, 100)  # the dimensions sub-element
    raw[160:168] = struct.pack("<2i", 2**20, 2**20)
    path.write_bytes(bytes(raw))
    with pytest.raises(RecordingError, match=r"dims\.mat: data declares 1048576x1048576"):
        load_recording(path, fs=1.0)


# ---------------------------------------------------------------- CSV and WAV channels


def _three_columns(path: Path) -> Path:
    x = _tone()
    rows = [f"{i / 1000:.3f},{a!r},{-a!r}" for i, a in enumerate(x.tolist())]
    path.write_text("time_s,accel_x,accel_y\n" + "\n".join(rows) + "\n")
    return path


def test_csv_columns_by_name_or_index(tmp_path):
    path = _three_columns(tmp_path / "rig.csv")
    with pytest.raises(RecordingError) as caught:
        load_recording(path, fs=1000.0)
    message = str(caught.value)
    assert str(path) in message
    assert "3 columns (0 'time_s', 1 'accel_x', 2 'accel_y'): pass channel=" in message
    rec = load_recording(path, fs=1000.0, channel="accel_y")
    np.testing.assert_array_equal(rec.signal, -_tone())
    assert rec.channel == "accel_y"
    assert load_recording(path, fs=1000.0, channel=1).channel == "accel_x"
    with pytest.raises(RecordingError, match="'z' is neither a column index 0-2 nor a header"):
        load_recording(path, fs=1000.0, channel="z")
    # One numeric column among text ones is taken without asking.
    dated = tmp_path / "dated.csv"
    dated.write_text("date,g\n" + "\n".join(f"2026-01-01,{v!r}" for v in _tone().tolist()) + "\n")
    rec = load_recording(dated, fs=1000.0)
    assert rec.channel == "g" and rec.signal.size == N
    with pytest.raises(RecordingError, match="variable applies to .mat and .npz"):
        load_recording(dated, fs=1000.0, variable="g")


def test_wav_channels(tmp_path):
    x = np.round(_tone(scale=0.4) * 32767).astype(np.int16)
    path = tmp_path / "two.wav"
    scipy.io.wavfile.write(path, 25600, np.stack([x, -x], axis=1))
    with pytest.raises(RecordingError, match=r"two\.wav: the \.wav file holds 2 channels"):
        load_recording(path)
    rec = load_recording(path, channel="1")
    np.testing.assert_array_equal(rec.signal, -x / 32768.0)
    assert rec.channel == "1" and rec.info["fs_source"] == "file header"
    truncated = tmp_path / "cut.wav"
    truncated.write_bytes(path.read_bytes()[:-1000])
    with pytest.raises(RecordingError, match=r"cut\.wav: truncated"):
        load_recording(truncated, channel=0)


# ---------------------------------------------------------------- overrides the file contradicts


def test_overrides_that_contradict_the_file_are_warned(tmp_path):
    path = tmp_path / "sim.npz"
    np.savez(path, signal=_tone(), fs=20000.0, rpm=1750.0)
    assert load_recording(path, fs=20000.0, rpm=1780.0).warnings == ()  # within 2 %
    rec = load_recording(path, fs=48000.0, rpm=1800.0)
    assert rec.fs == 48000.0 and rec.rpm == 1800.0
    assert rec.info["fs_source"] == rec.info["rpm_source"] == "given"
    fs_warning, rpm_warning = rec.warnings
    assert "fs 48000 Hz departs from the 20000 Hz the file's variable fs says" in fs_warning
    assert "rpm 1800 rpm departs from the 1750 rpm" in rpm_warning and "+2.9 %" in rpm_warning

    wav = tmp_path / "mono.wav"
    scipy.io.wavfile.write(wav, 12000, _tone().astype(np.float32))
    (warning,) = load_recording(wav, fs=12001.0).warnings
    assert "12000 Hz the file's header says" in warning


def test_cwru_overrides_are_warned():
    path = CWRU_DIR / "132.mat"
    if not path.is_file():
        pytest.skip(f"CWRU record {path} is absent")
    rec = load_recording(path, fs=120000.0)
    assert rec.fs == 120000.0 and rec.info["fs_source"] == "given"
    assert rec.warnings == (
        "the given fs 120000 Hz departs from the 12000 Hz the CWRU catalog says for record 132 "
        "(+900.0 %); the analysis uses 120000 Hz",
    )
    (warning,) = load_recording(path, rpm=175.0).warnings
    assert "175 rpm departs from the 1750 rpm the file's X132RPM says" in warning
    assert load_recording(path, rpm=1760.0).warnings == ()
    plain = load_recording(path)
    assert plain.warnings == () and plain.info["fs_source"] == "CWRU catalog (record 132)"
    assert plain.info["rpm_source"] == "variable X132RPM"


# ---------------------------------------------------------------- scale


@pytest.mark.parametrize(
    "signal, match",
    [
        (np.zeros(N), "all zeros"),
        (np.full(N, 3.5), r"constant \(3.5 throughout\)"),
        (_tone(scale=1e-310), "subnormal"),
    ],
)
def test_unusable_scales_refused_at_load(tmp_path, signal, match):
    path = tmp_path / "x.npz"
    np.savez(path, signal=signal, fs=12000.0, rpm=1750.0)
    with pytest.raises(RecordingError, match=rf"x\.npz: signal is {match}"):
        load_recording(path)


# ---------------------------------------------------------------- the CLI


def test_cli_loader_options_and_refusals(tmp_path, capsys):
    # Refusals before any analysis: each names the file and says what to pass.
    mfpt = _mfpt(tmp_path / "mfpt.mat")
    assert main(["diagnose", str(mfpt)]) == 2
    err = capsys.readouterr().err
    assert f"bearing-jax: error: {mfpt}: the file stores no shaft speed: pass --rpm" in err
    assert "--shaft-hz-variable naming one of bearing.sr = 97656, bearing.rate = 25" in err
    assert "note: signal from variable bearing.gs" in err
    assert "note: fs 97656 Hz from variable bearing.sr" in err

    csv = _three_columns(tmp_path / "rig.csv")
    assert main(["diagnose", str(csv), "--fs", "1000", "--rpm", "600"]) == 2
    assert "3 columns (0 'time_s', 1 'accel_x', 2 'accel_y')" in capsys.readouterr().err
    # A chosen column that passes the loader reaches the diagnosis's own checks (too short).
    assert main(["diagnose", str(csv), "--fs", "1000", "--rpm", "60", "--channel", "accel_y"])
    err = capsys.readouterr().err
    assert f"bearing-jax: error: {csv}: signal too short" in err

    for argv, message in [
        (["--fs", "1000", "--fs-variable", "a"], "--fs and --fs-variable both give"),
        (["--rpm", "600", "--shaft-hz-variable", "a"], "--rpm and --shaft-hz-variable both"),
        (["--variable", "nope"], "variable 'nope' not found"),
    ]:
        assert main(["diagnose", str(mfpt), *argv]) == 2
        assert message in capsys.readouterr().err


# ---------------------------------------------------------------- untrusted files (fuzz)


def _valid_files(tmp: Path) -> dict[str, bytes]:
    """Small valid recordings of each format (200 samples: loadable, but too short to
    diagnose, so nothing derived from them is ever analysed)."""
    x = _tone(200)
    files = {}
    buffer = io.BytesIO()
    np.savez(buffer, signal=x, fs=12000.0, rpm=1750.0)
    files[".npz"] = buffer.getvalue()
    buffer = io.BytesIO()
    scipy.io.savemat(buffer, {"bearing": {"gs": x[:, None], "sr": 12000.0, "rpm": 1750.0}})
    files[".mat"] = buffer.getvalue()
    path = tmp / "base.h5"
    _v73(path, x[:, None], fs=12000.0, rpm=1750.0)
    files[".mat73"] = path.read_bytes()
    buffer = io.BytesIO()
    with wave.open(buffer, "wb") as out:
        out.setnchannels(1)
        out.setsampwidth(2)
        out.setframerate(12000)
        out.writeframes(np.round(x * 1e4).astype("<i2").tobytes())
    files[".wav"] = buffer.getvalue()
    files[".csv"] = ("g\n" + "\n".join(repr(float(v)) for v in x)).encode()
    files[".txt"] = "\n".join(repr(float(v)) for v in x).encode()
    return files


def _npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, content in arrays.items():
            archive.writestr(
                name + ".npy", content if isinstance(content, bytes) else _npy(content)
            )
    return buffer.getvalue()


def _bad_contents(x: np.ndarray) -> dict[str, tuple[str, bytes]]:
    """Named files of wrong shapes, non-finite values and huge declared sizes."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (2**40,)}
    )
    mat = io.BytesIO()
    scipy.io.savemat(mat, {"data": x, "fs": 12000.0, "rpm": 1750.0})
    huge_mat = bytearray(mat.getvalue())
    huge_mat[160:168] = struct.pack("<2i", 2**30, 2**30)
    wav = io.BytesIO()
    scipy.io.wavfile.write(wav, 12000, x.astype(np.float32))
    huge_wav = bytearray(wav.getvalue())
    data_at = huge_wav.index(b"data")
    huge_wav[data_at + 4 : data_at + 8] = struct.pack("<I", 0xFFFFFFF0)
    nan = x.copy()
    nan[7] = np.nan
    inf_mat = io.BytesIO()
    scipy.io.savemat(inf_mat, {"x": np.r_[x, np.inf], "fs": 1.0})
    return {
        "cube": (".npz", _npz_bytes(signal=np.ones((20, 20, 20)), fs=np.float64(1.0))),
        "scalar": (".npz", _npz_bytes(signal=np.float64(1.0), fs=np.float64(1.0))),
        "square": (".npz", _npz_bytes(signal=np.ones((80, 80)), fs=np.float64(1.0))),
        "text": (".npz", _npz_bytes(signal=np.array(["a"] * 100), fs=np.float64(1.0))),
        "nan": (".npz", _npz_bytes(signal=nan, fs=np.float64(1.0), rpm=np.float64(60.0))),
        "huge": (".npz", _npz_bytes(signal=header.getvalue() + b"\0" * 64)),
        "huge_mat": (".mat", bytes(huge_mat)),
        "inf_mat": (".mat", inf_mat.getvalue()),
        "huge_wav": (".wav", bytes(huge_wav)),
        "nan_csv": (".csv", b"g\n" + b"1.0\n" * 100 + b"nan\n"),
        "ragged_csv": (".csv", b"a,b\n" + b"1.0,2.0\n" * 100 + b"3.0\n"),
    }


@pytest.mark.parametrize("name", sorted(_bad_contents(_tone(200))))
def test_bad_contents_exit_2_naming_the_file(tmp_path, capsys, name):
    suffix, content = _bad_contents(_tone(200))[name]
    path = tmp_path / f"{name}{suffix}"
    path.write_bytes(content)
    assert main(["diagnose", str(path), "--fs", "12000", "--rpm", "1750"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.startswith(f"bearing-jax: error: {path}: ")
    assert "too short" not in err  # refused for what is wrong with it, at load


_EXTENSIONS = (".mat", ".npz", ".wav", ".csv", ".txt")
_MAGIC = {
    ".mat": b"MATLAB 5.0 MAT-file".ljust(124) + b"\x00\x01IM",
    ".npz": b"PK\x03\x04",
    ".wav": b"RIFF\xff\x00\x00\x00WAVEfmt ",
    ".mat73": b"\x89HDF\r\n\x1a\n",
}


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(data=st.data())
def test_untrusted_files_exit_2_naming_the_file(tmp_path, capsys, data):
    case = data.draw(st.sampled_from(["random", "magic", "truncated", "flipped", "bad"]))
    if case == "random":
        suffix = data.draw(st.sampled_from(_EXTENSIONS))
        content = data.draw(st.binary(min_size=1, max_size=600))
    elif case == "magic":
        kind = data.draw(st.sampled_from(sorted(_MAGIC)))
        suffix = ".mat" if kind == ".mat73" else kind
        content = _MAGIC[kind] + data.draw(st.binary(max_size=600))
    elif case in ("truncated", "flipped"):
        files = _valid_files(tmp_path)
        kind = data.draw(st.sampled_from(sorted(files)))
        suffix = ".mat" if kind == ".mat73" else kind
        whole = files[kind]
        if case == "truncated":
            content = whole[: data.draw(st.integers(1, len(whole)))]
        else:  # a few bytes overwritten anywhere, headers included
            content = bytearray(whole)
            for _ in range(data.draw(st.integers(1, 8))):
                content[data.draw(st.integers(0, len(whole) - 1))] = data.draw(st.integers(0, 255))
            content = bytes(content)
    else:
        bad = _bad_contents(_tone(200))
        name = data.draw(st.sampled_from(sorted(bad)))
        suffix, content = bad[name]
    path = tmp_path / f"untrusted{suffix}"
    path.write_bytes(content)
    extra = data.draw(st.sampled_from([[], ["--fs", "12000", "--rpm", "1750"]]))
    capsys.readouterr()
    code = main(["diagnose", str(path), *extra])
    out, err = capsys.readouterr()
    assert code == 2, (case, suffix, err)
    assert out == ""
    assert f"bearing-jax: error: {path}" in err or f"bearing-jax: error: {path.name}" in err, err
    assert "Traceback" not in err


def test_json_names_the_sources(tmp_path, capsys):
    # Whatever the diagnosis, the JSON says which variable, channel, fs and rpm source it used.
    pytest.importorskip("jax")
    path = CWRU_DIR / "132.mat"
    if not path.is_file():
        pytest.skip(f"CWRU record {path} is absent")
    assert main(["diagnose", str(path), "--rpm", "175", "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["fault"] == "none"
    assert out["recording"] | {"file": ""} == {
        "file": "",
        "record": 132,
        "variable": "X132_DE_time",
        "channel": "DE",
        "fs": 12000.0,
        "fs_source": "CWRU catalog (record 132)",
        "rpm": 175.0,
        "rpm_source": "given",
        "units": "g",
        "samples": 121410,
    }
    (warning,) = out["warnings"]
    assert "175 rpm departs from the 1750 rpm the file's X132RPM says" in warning
    assert f"warning: {warning}" in captured.err
