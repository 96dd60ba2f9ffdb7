"""Recording loaders: the real CWRU records, the file traps, every format's round trip, and the
refusal of bad files with a `RecordingError` that names the file and the problem."""

import ast
import io
import pickle
import wave
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import scipy.io.wavfile

from bearing_jax.data import (
    CWRU_CATALOG,
    MIN_SAMPLES,
    CatalogEntry,
    Recording,
    RecordingError,
    catalog_entry,
    cwru_record_number,
    load_recording,
)

CWRU_DIR = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "cwru"
DATA_MODULE = Path(__file__).resolve().parents[1] / "bearing_jax" / "data.py"


def _readme_table() -> list[tuple]:
    """The records table of the CWRU folder's README.md: record, fault, diameter (in), load
    (hp), rpm in file, fs (Hz), samples, channels present ("DE FE BA"); [] without it."""
    readme = CWRU_DIR / "README.md"
    if not readme.is_file():
        return []
    rows = []
    for line in readme.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 8 or not cells[0].isdigit():
            continue
        record, fault, diameter, load, rpm, fs, samples, variables = cells
        channels = " ".join(c for c in ("DE", "FE", "BA") if f"_{c}_time" in variables)
        diameter_in = None if diameter == "-" else float(diameter)
        row = (int(record), fault.split()[0], diameter_in, int(load), float(rpm), int(fs))
        rows.append((*row, int(samples), channels))
    return rows


README_TABLE = _readme_table()

needs_cwru = pytest.mark.skipif(
    not CWRU_DIR.is_dir(),
    reason=f"CWRU records not found at {CWRU_DIR} (the shared data folder is absent)",
)


def _cwru_file(record: int) -> Path:
    path = CWRU_DIR / f"{record}.mat"
    if not path.is_file():
        pytest.skip(f"CWRU record {path} is absent")
    return path


def _tone(n: int = 4096, fs: float = 12000.0) -> np.ndarray:
    t = np.arange(n) / fs
    return 0.3 * np.sin(2 * np.pi * 157.0 * t) + 0.05 * np.cos(2 * np.pi * 1234.0 * t)


def _mat(path: Path, **variables) -> Path:
    scipy.io.savemat(path, variables)
    return path


# ---------------------------------------------------------------- the real CWRU records


@needs_cwru
@pytest.mark.parametrize(
    "record, fault, diameter, load, rpm, fs, samples, channels",
    README_TABLE,
    ids=[str(row[0]) for row in README_TABLE],
)
def test_real_cwru_record(record, fault, diameter, load, rpm, fs, samples, channels):
    rec = load_recording(_cwru_file(record))
    assert rec.record == record
    assert rec.fs == fs
    assert rec.rpm == rpm
    assert rec.signal.shape == (samples,)
    assert rec.signal.dtype == np.float64
    assert np.isfinite(rec.signal).all()
    assert rec.channel == "DE" and rec.units == "g"
    assert rec.info["fault"] == fault
    assert rec.info["diameter_in"] == diameter
    assert rec.info["load_hp"] == load
    assert rec.info["variable"] == f"X{record:03d}_DE_time"
    assert rec.duration_s == pytest.approx(samples / fs)
    # Every channel the file holds has the same length; a missing one is refused.
    for channel in ("FE", "BA"):
        if channel in channels.split():
            assert load_recording(_cwru_file(record), channel=channel).signal.shape == (samples,)
        else:
            with pytest.raises(RecordingError, match=f"no {channel} channel"):
                load_recording(_cwru_file(record), channel=channel)


@needs_cwru
@pytest.mark.parametrize("record, rms_g", [(97, 0.07), (107, 0.30), (132, 0.57)])
def test_real_cwru_units_are_g(record, rms_g):
    # The README's drive-end rms values: a check that the samples are in g, not m/s^2.
    signal = load_recording(_cwru_file(record)).signal
    assert np.sqrt(np.mean(signal**2)) == pytest.approx(rms_g, rel=0.1)


@needs_cwru
def test_real_missing_ba_channel_lists_what_is_there():
    path = _cwru_file(109)
    with pytest.raises(RecordingError) as caught:
        load_recording(path, channel="BA")
    message = str(caught.value)
    assert str(path) in message and "BA" in message and "DE, FE" in message


@needs_cwru
def test_real_overrides():
    rec = load_recording(_cwru_file(132), fs=12800.0, rpm=1751.5)
    assert rec.fs == 12800.0 and rec.rpm == 1751.5


# ---------------------------------------------------------------- .mat traps (crafted files)


def test_mat_picks_the_named_records_arrays(tmp_path):
    # The official 99.mat also carries record 98's arrays: the file name decides.
    x98, x99 = _tone(), 2.0 * _tone() + 0.1
    path = _mat(
        tmp_path / "99.mat",
        X098_DE_time=x98[:, None],
        X098_FE_time=x98[:, None],
        X098RPM=np.array([[1772]], dtype=np.uint16),
        X099_DE_time=x99[:, None],
        X099_FE_time=-x99[:, None],
        X099RPM=np.array([[1750]], dtype=np.uint16),
    )
    rec = load_recording(path)
    np.testing.assert_array_equal(rec.signal, x99)
    assert rec.record == 99 and rec.rpm == 1750.0
    assert rec.fs == 48000.0  # the normal baseline is sampled at 48 kHz
    assert rec.info["fault"] == "none" and rec.info["variable"] == "X099_DE_time"
    np.testing.assert_array_equal(load_recording(path, channel="fe").signal, -x99)
    # A CWRU variable named outright: its own record's catalog entry and speed.
    rec = load_recording(path, variable="X098_DE_time")
    np.testing.assert_array_equal(rec.signal, x98)
    assert (rec.record, rec.rpm, rec.channel, rec.info["load_hp"]) == (98, 1772.0, "DE", 1)
    with pytest.raises(RecordingError, match="variable= or channel=, not both"):
        load_recording(path, variable="X098_DE_time", channel="FE")
    with pytest.raises(RecordingError, match="CWRU record stores no sample-rate variable"):
        load_recording(path, fs_variable="X099RPM")


def test_mat_record_from_the_single_family_when_the_name_has_none(tmp_path):
    x = _tone()
    path = _mat(tmp_path / "mystery.mat", X130_DE_time=x[:, None], X130RPM=np.array([[1796]]))
    rec = load_recording(path)
    assert rec.record == 130 and rec.fs == 12000.0 and rec.rpm == 1796.0
    assert rec.info["location"] == "6"


def test_mat_renamed_download_form(tmp_path):
    path = _mat(tmp_path / "12k_Drive_End_OR007@6_2_132.mat", X132_DE_time=_tone()[:, None])
    assert cwru_record_number(path) == 132
    rec = load_recording(path)
    assert rec.record == 132 and rec.rpm is None  # no RPM variable: unknown, not guessed


def test_mat_named_record_stored_under_another_number(tmp_path):
    # The official 174.mat (48 kHz, inner race 0.014") stores its arrays as X173_*.
    x = _tone()
    path = _mat(tmp_path / "174.mat", X173_DE_time=x[:, None], X173RPM=np.array([[1797]]))
    rec = load_recording(path)
    np.testing.assert_array_equal(rec.signal, x)
    assert rec.record == 174 and rec.fs == 48000.0 and rec.rpm == 1797.0
    assert rec.info["variable"] == "X173_DE_time"


def test_mat_ambiguous_families_refused(tmp_path):
    path = _mat(
        tmp_path / "mixed.mat", X105_DE_time=_tone()[:, None], X106_DE_time=_tone()[:, None]
    )
    with pytest.raises(RecordingError, match=r"cannot tell which record.*X105, X106"):
        load_recording(path)


def test_mat_missing_channel_is_a_clear_error(tmp_path):
    path = _mat(tmp_path / "109.mat", X109_DE_time=_tone()[:, None], X109_FE_time=_tone()[:, None])
    with pytest.raises(RecordingError, match=r"109\.mat: record 109 has no BA channel.*DE, FE"):
        load_recording(path, channel="BA")
    with pytest.raises(RecordingError, match="channel must be one of DE, FE, BA"):
        load_recording(path, channel="XX")


def test_mat_unknown_record_needs_fs(tmp_path):
    path = _mat(tmp_path / "999.mat", X999_DE_time=_tone()[:, None])
    with pytest.raises(RecordingError, match=r"999\.mat: record 999 is not in CWRU_CATALOG.*fs="):
        load_recording(path)
    rec = load_recording(path, fs=25600.0, rpm=1500.0)
    assert rec.record == 999 and rec.fs == 25600.0 and rec.rpm == 1500.0
    assert rec.info == {
        "variable": "X999_DE_time",
        "fs_source": "given",
        "rpm_source": "given",
        "warnings": [],
    }


def test_mat_without_cwru_variables_is_any_layout(tmp_path):
    # No X<nnn>_*_time variable: not a CWRU record, so the catalog (which knows a 105) is not
    # consulted for its sample rate.
    path = _mat(tmp_path / "105.mat", data=_tone())
    with pytest.raises(RecordingError, match=r"no sample rate.*data \(1x4096 float64\)"):
        load_recording(path)
    rec = load_recording(path, fs=5000.0)
    assert rec.record is None and rec.info["variable"] == "data" and rec.fs == 5000.0


def test_mat_truncated_file(tmp_path):
    whole = _mat(tmp_path / "whole.mat", X105_DE_time=_tone(20000)[:, None])
    cut = tmp_path / "105.mat"
    cut.write_bytes(whole.read_bytes()[:5000])
    with pytest.raises(RecordingError, match=r"105\.mat: .*corrupted"):
        load_recording(cut)


# ---------------------------------------------------------------- .npz, .wav, .csv round trips


def test_npz_round_trip(tmp_path):
    x = _tone()
    path = tmp_path / "sim.npz"
    np.savez(path, signal=x, fs=np.float64(20000.0), rpm=1772.0, units="m/s^2", t=np.arange(3))
    rec = load_recording(path)
    np.testing.assert_array_equal(rec.signal, x)
    assert (rec.fs, rec.rpm, rec.units, rec.channel, rec.record) == (
        20000.0,
        1772.0,
        "m/s^2",
        None,
        None,
    )
    assert rec.source == str(path)

    bare = tmp_path / "bare.npz"
    np.savez(bare, signal=x.astype(np.float32)[None, :], fs=12000)
    rec = load_recording(bare)
    assert rec.rpm is None and rec.units == "unknown" and rec.signal.shape == (x.size,)
    assert load_recording(bare, fs=1000.0, rpm=600.0).fs == 1000.0


def test_npz_without_fs(tmp_path):
    path = tmp_path / "nofs.npz"
    np.savez(path, signal=_tone())
    with pytest.raises(RecordingError, match=r"nofs\.npz: no sample rate.*fs="):
        load_recording(path)
    assert load_recording(path, fs=8000.0).fs == 8000.0
    np.savez(path, data=_tone(), fs=1.0)  # no "signal": the only signal-like array is read
    assert load_recording(path).info["variable"] == "data"


class _Trap:
    """Unpickling this calls open(marker, "w"): the marker file tells an unpickle happened."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def test_npz_object_array_refused_without_unpickling(tmp_path):
    marker = tmp_path / "unpickled"
    path = tmp_path / "evil.npz"
    trap = np.empty(MIN_SAMPLES, dtype=object)
    trap[:] = [_Trap(marker)] * MIN_SAMPLES
    np.savez(path, signal=trap, fs=12000.0)
    with pytest.raises(RecordingError, match=r"evil\.npz: 'signal' is an object array"):
        load_recording(path)
    assert not marker.exists()

    # A bare pickle under an .npz name is refused too.
    pickled = tmp_path / "pickle.npz"
    pickled.write_bytes(pickle.dumps(_Trap(marker)))
    with pytest.raises(RecordingError, match=r"pickle\.npz: not a readable \.npz"):
        load_recording(pickled)
    assert not marker.exists()


def test_wav_round_trip(tmp_path):
    x = _tone()
    left = np.round(x * 32767).astype(np.int16)
    right = np.round(-0.5 * x * 32767).astype(np.int16)
    path = tmp_path / "stereo.wav"
    scipy.io.wavfile.write(path, 44100, np.stack([left, right], axis=1))
    with pytest.raises(RecordingError, match=r"stereo\.wav: .*holds 2 channels.*index 0-1"):
        load_recording(path)
    rec = load_recording(path, channel=0)
    assert rec.fs == 44100.0 and rec.channel == "0" and rec.units == "full scale"
    np.testing.assert_allclose(rec.signal, x, atol=1 / 32767)
    for channel in (1, "1", np.int64(1)):
        np.testing.assert_allclose(
            load_recording(path, channel=channel).signal, -0.5 * x, atol=1 / 32767
        )
    with pytest.raises(RecordingError, match="channel 2 is not an index 0-1 of the file's 2"):
        load_recording(path, channel=2)
    with pytest.raises(RecordingError, match="'FE' is not an index 0-1"):
        load_recording(path, channel="FE")

    mono = tmp_path / "mono.wav"
    scipy.io.wavfile.write(mono, 12000, x.astype(np.float32))
    rec = load_recording(mono, rpm=1797.0)
    np.testing.assert_allclose(rec.signal, x, rtol=1e-6)
    assert rec.fs == 12000.0 and rec.rpm == 1797.0


def test_wav_unsigned_8_bit(tmp_path):
    buffer = io.BytesIO()
    with wave.open(buffer, "wb") as out:
        out.setnchannels(1)
        out.setsampwidth(1)
        out.setframerate(8000)
        out.writeframes(bytes([0, 128, 255] * 100))
    path = tmp_path / "u8.wav"
    path.write_bytes(buffer.getvalue())
    signal = load_recording(path).signal
    np.testing.assert_allclose(signal[:3], [-1.0, 0.0, 127 / 128])


def test_csv_and_txt_round_trip(tmp_path):
    x = _tone()
    csv = tmp_path / "rec.csv"
    csv.write_text("accel_g\n" + "\n".join(repr(float(v)) for v in x) + "\n")
    rec = load_recording(csv, fs=12000.0, rpm=1750.0)
    np.testing.assert_array_equal(rec.signal, x)
    assert rec.fs == 12000.0 and rec.rpm == 1750.0 and rec.channel is None

    txt = tmp_path / "rec.txt"
    np.savetxt(txt, x, header="drive end, g")  # a '#' comment header
    np.testing.assert_allclose(load_recording(txt, fs=12000.0).signal, x, rtol=1e-15)


def test_csv_needs_fs_and_one_column(tmp_path):
    csv = tmp_path / "rec.csv"
    csv.write_text("\n".join(str(v) for v in _tone()))
    with pytest.raises(RecordingError, match=r"rec\.csv: .*does not store its sample rate.*fs="):
        load_recording(csv)
    two = tmp_path / "two.csv"
    np.savetxt(two, np.stack([_tone(), _tone()], axis=1), delimiter=",")
    with pytest.raises(RecordingError, match=r"2 columns \(0, 1\): pass channel="):
        load_recording(two, fs=1.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("x\n" + "1.0\n" * 100 + "oops\n")
    with pytest.raises(RecordingError, match=r"bad\.csv: unparsable numeric column"):
        load_recording(bad, fs=1.0)
    with pytest.raises(RecordingError, match="'FE' is neither a column index 0-0 nor"):
        load_recording(csv, fs=1.0, channel="FE")


# ---------------------------------------------------------------- bad files and bad values


def _write_nan_npz(path):
    x = _tone()
    x[100] = np.nan
    np.savez(path, signal=x, fs=12000.0)


def _write_inf_csv(path):
    path.write_text("\n".join(["1.0"] * 100 + ["inf"]))


BAD_FILES = [
    (
        "nan.npz",
        _write_nan_npz,
        {},
        r"non-finite values.*1 of 4096 samples, the first at sample 100",
    ),
    (
        "inf.csv",
        _write_inf_csv,
        {"fs": 1.0},
        r"non-finite values.*1 of 101 samples, the first at sample 100",
    ),
    ("empty.mat", lambda p: p.write_bytes(b""), {}, r"empty file \(0 bytes\)"),
    ("empty.csv", lambda p: p.write_bytes(b""), {"fs": 1.0}, r"empty file"),
    ("garbage.mat", lambda p: p.write_bytes(bytes(range(256)) * 8), {}, "not a readable MATLAB"),
    ("garbage.npz", lambda p: p.write_bytes(b"PK\x03\x04" + b"\x00" * 200), {}, "not a readable"),
    ("garbage.wav", lambda p: p.write_bytes(b"RIFF" + b"\x01" * 200), {}, "not a readable .wav"),
    ("binary.csv", lambda p: p.write_bytes(b"\xff\xfe\x00\x81" * 50), {"fs": 1.0}, "not a UTF-8"),
    ("header.csv", lambda p: p.write_text("accel\n"), {"fs": 1.0}, "no numeric data"),
    ("signal.h5", lambda p: p.write_bytes(b"\x89HDF"), {}, r"unknown extension '\.h5'"),
    ("noext", lambda p: p.write_bytes(b"1"), {}, r"unknown extension '\(none\)'"),
    ("short.npz", lambda p: np.savez(p, signal=np.ones(10), fs=1.0), {}, "10 samples, fewer"),
    (
        "matrix.npz",
        lambda p: np.savez(p, signal=np.ones((100, 2)), fs=1.0),
        {},
        r"signal \(100x2\) holds 2 channels: pass channel=",
    ),
    (
        "complex.npz",
        lambda p: np.savez(p, signal=np.ones(100, complex), fs=1.0),
        {},
        "'signal' is 100 complex, not real numbers",
    ),
    ("zerofs.npz", lambda p: np.savez(p, signal=_tone(), fs=0.0), {}, "fs must be a positive"),
    ("fsarray.npz", lambda p: np.savez(p, signal=_tone(), fs=[1.0, 2.0]), {}, "'fs' must be a"),
    ("rpm.npz", lambda p: np.savez(p, signal=_tone(), fs=1.0, rpm=-5.0), {}, "rpm must be a"),
    ("ok.npz", lambda p: np.savez(p, signal=_tone(), fs=1.0), {"fs": -1.0}, "fs must be a"),
    ("ok2.npz", lambda p: np.savez(p, signal=_tone(), fs=1.0), {"rpm": np.nan}, "rpm must be a"),
    ("ok3.wav", lambda p: scipy.io.wavfile.write(p, 8000, _tone()), {"fs": 0}, "fs must be a"),
]


@pytest.mark.parametrize("name, write, kwargs, match", BAD_FILES, ids=[row[0] for row in BAD_FILES])
def test_bad_files_raise_recording_error(tmp_path, name, write, kwargs, match):
    path = tmp_path / name
    write(path)
    with pytest.raises(RecordingError, match=match) as caught:
        load_recording(path, **kwargs)
    assert str(path) in str(caught.value)  # the message names the file
    assert isinstance(caught.value, ValueError)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(RecordingError, match=r"gone\.mat: no such file"):
        load_recording(tmp_path / "gone.mat")
    folder = tmp_path / "folder.mat"
    folder.mkdir()
    with pytest.raises(RecordingError, match="not a regular file"):
        load_recording(folder)


def test_recording_is_frozen_and_read_only():
    x = _tone()
    rec = Recording(signal=x[None, :], fs=np.float32(12000), rpm=1797)
    assert rec.signal.shape == x.shape and isinstance(rec.fs, float) and rec.rpm == 1797.0
    x[0] = 99.0
    assert rec.signal[0] != 99.0  # a private copy
    with pytest.raises(ValueError, match="read-only"):
        rec.signal[0] = 1.0
    with pytest.raises(AttributeError):
        rec.fs = 1.0
    with pytest.raises(RecordingError, match=r"^recording: .*fs must be"):
        Recording(signal=x, fs=True)


# ---------------------------------------------------------------- the catalog


def test_catalog_facts():
    e130 = catalog_entry(130)
    assert (e130.fault, e130.diameter_in, e130.load_hp, e130.location) == ("outer", 0.007, 0, "6")
    assert (e130.fs, e130.rpm_nominal, e130.bearing, e130.fault_end) == (
        12000.0,
        1797.0,
        "6205",
        "drive",
    )
    e209 = catalog_entry(209)
    assert (e209.fault, e209.diameter_in, e209.location) == ("inner", 0.021, None)
    for record, load in zip((97, 98, 99, 100), range(4), strict=True):
        entry = catalog_entry(record)
        assert (entry.fault, entry.diameter_in, entry.load_hp, entry.fs) == (
            "none",
            None,
            load,
            48000.0,
        )
    assert all(catalog_entry(r).bearing == "NTN" for r in range(3001, 3009))
    assert [catalog_entry(r).fault for r in (3001, 3005)] == ["inner", "ball"]
    assert catalog_entry(217).load_hp == 3 and 216 not in CWRU_CATALOG
    # The 12 kHz 0.007" outer race @12:00 group has no 157 (the Data Center's own numbering).
    assert [catalog_entry(r).load_hp for r in (156, 158, 159, 160)] == [0, 1, 2, 3]
    assert 157 not in CWRU_CATALOG
    assert catalog_entry(313).fault_end == "fan" and catalog_entry(313).bearing == "6203"
    assert catalog_entry(np.int64(132)).load_hp == 2
    with pytest.raises(KeyError, match="157"):
        catalog_entry(157)


def test_catalog_is_consistent():
    # 4 normal + 60 (12 kHz drive end) + 52 (48 kHz drive end) + 45 (12 kHz fan end) records.
    counts = {}
    for record, entry in CWRU_CATALOG.items():
        assert isinstance(entry, CatalogEntry) and entry.record == record
        key = (entry.fault_end, entry.fs)
        counts[key] = counts.get(key, 0) + 1
        assert entry.rpm_nominal == {0: 1797.0, 1: 1772.0, 2: 1750.0, 3: 1730.0}[entry.load_hp]
        assert entry.fault in ("none", "inner", "ball", "outer")
        assert (entry.location is not None) == (entry.fault == "outer")
        assert entry.location in (None, "6", "3", "12")
        assert (entry.diameter_in is None) == (entry.fault == "none")
        assert entry.diameter_in in (None, 0.007, 0.014, 0.021, 0.028)
        assert entry.fault_end in (None, "drive", "fan")
        if entry.fault_end == "fan":
            assert entry.fs == 12000.0
    assert counts == {
        (None, 48000.0): 4,
        ("drive", 12000.0): 60,
        ("drive", 48000.0): 52,
        ("fan", 12000.0): 45,
    }
    assert len(CWRU_CATALOG) == 161
    with pytest.raises(TypeError):
        CWRU_CATALOG[1] = CWRU_CATALOG[97]


@pytest.mark.parametrize(
    "name, number",
    [
        ("132.mat", 132),
        ("/x/y/097.mat", 97),
        ("3001.mat", 3001),
        ("48k_Drive_End_IR014_0_174.mat", 174),
        ("normal_0_97.mat", 97),
        ("IR007_0.mat", None),
        ("mystery.mat", None),
    ],
)
def test_cwru_record_number(name, number):
    assert cwru_record_number(name) == number


def test_data_module_stands_alone():
    # The loaders need numpy and scipy only: no jax, and nothing else from bearing_jax.
    tree = ast.parse(DATA_MODULE.read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, "data.py must not import from its own package"
            imported.add(node.module.split(".")[0])
    assert imported <= {
        "__future__",
        "collections",
        "csv",
        "dataclasses",
        "h5py",
        "math",
        "numpy",
        "os",
        "pathlib",
        "re",
        "scipy",
        "struct",
        "types",
        "typing",
        "warnings",
    }, imported
