"""Bearing geometry, presets and the kinematic fault frequencies.

All lengths in metres, angles in radians, speeds in rev/min only where the name says `rpm`.
"""

from __future__ import annotations

import math
import numbers
import os
import tomllib
from pathlib import Path

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax import Array
from jax.typing import ArrayLike

from ._precision import traced

_INCH = 25.4e-3
_MM = 1e-3


class BearingGeometry(eqx.Module):
    """Geometry and material of a deep-groove ball bearing.

    Attributes:
        name: preset name, for reports.
        n_balls: number of balls Z (static: it sets array shapes).
        ball_diameter: ball diameter d (m).
        pitch_diameter: pitch diameter D (m).
        contact_angle: contact angle alpha (rad).
        inner_conformity: inner groove radius over ball diameter f_i (-).
        outer_conformity: outer groove radius over ball diameter f_o (-).
        young_modulus: Young's modulus of balls and races E (Pa).
        poisson_ratio: Poisson's ratio nu (-).
        source: where the figures come from, for reports.

    A geometry that cannot exist is refused (ValueError naming the field): fewer than 3
    balls, a ball not smaller than the pitch diameter, neighbouring balls that overlap
    (d >= D sin(pi / Z), which also rules out Z d >= pi D), a contact angle outside
    [0, 45) deg, a groove not wider than the ball (conformity <= 0.5) or an unphysical
    material. Traced fields (under `jax.jit` or `grad`) are not inspected.
    """

    name: str = eqx.field(static=True)
    n_balls: int = eqx.field(static=True)
    ball_diameter: float
    pitch_diameter: float
    contact_angle: float = 0.0
    inner_conformity: float = 0.52
    outer_conformity: float = 0.52
    young_modulus: float = 208e9
    poisson_ratio: float = 0.3
    source: str = eqx.field(default="", static=True)

    def __check_init__(self):
        _check_geometry(self)

    def as_dict(self) -> dict:
        """The geometry as a data sheet gives it (mm, deg, GPa), for reports and JSON."""
        return {
            "name": self.name,
            "balls": self.n_balls,
            "ball_diameter_mm": float(self.ball_diameter) / _MM,
            "pitch_diameter_mm": float(self.pitch_diameter) / _MM,
            "contact_angle_deg": math.degrees(float(self.contact_angle)),
            "inner_conformity": float(self.inner_conformity),
            "outer_conformity": float(self.outer_conformity),
            "young_modulus_gpa": float(self.young_modulus) / 1e9,
            "poisson_ratio": float(self.poisson_ratio),
            "source": self.source,
        }

    @property
    def diameter_ratio(self) -> Array:
        """d cos(alpha) / D (-)."""
        return self.ball_diameter * jnp.cos(self.contact_angle) / self.pitch_diameter

    @property
    def outer_race_radius(self) -> Array:
        """Radius of the outer-race contact track, (D + d) / 2 (m)."""
        return 0.5 * (self.pitch_diameter + self.ball_diameter)

    @property
    def inner_race_radius(self) -> Array:
        """Radius of the inner-race contact track, (D - d) / 2 (m)."""
        return 0.5 * (self.pitch_diameter - self.ball_diameter)

    @property
    def ball_radius(self) -> Array:
        """Ball radius d / 2 (m)."""
        return 0.5 * self.ball_diameter

    @property
    def ball_spacing(self) -> float:
        """Angle between neighbouring balls, 2 pi / Z (rad)."""
        return 2.0 * math.pi / self.n_balls


MAX_CONTACT_ANGLE_DEG = 45.0
"""Contact angles from 0 up to (not including) this are accepted: a deep-groove or
angular-contact ball bearing under a mainly radial load."""
MIN_BALLS = 3


def _concrete(x) -> float | None:
    """`x` as a float, or None where it is traced (nothing to check while tracing)."""
    if traced(x):
        return None
    try:
        return float(np.asarray(x))
    except TypeError:  # not a number (None, say): the fields' own types are not checked here
        return None


def _check_geometry(g: BearingGeometry) -> None:
    z = g.n_balls
    if isinstance(z, bool) or not isinstance(z, numbers.Integral) or z < MIN_BALLS:
        raise ValueError(f"a bearing needs at least {MIN_BALLS} balls, got {z!r}")
    d, pitch = _concrete(g.ball_diameter), _concrete(g.pitch_diameter)
    for label, value in (("ball diameter", d), ("pitch diameter", pitch)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ValueError(f"the {label} must be a positive length, got {value!r} m")
    if d is not None and pitch is not None:
        if d >= pitch:
            raise ValueError(
                f"the ball diameter ({d / _MM:g} mm) must be below the pitch diameter"
                f" ({pitch / _MM:g} mm)"
            )
        room = pitch * math.sin(math.pi / z)
        if d >= room:
            raise ValueError(
                f"{z} balls of {d / _MM:g} mm overlap on a {pitch / _MM:g} mm pitch circle:"
                f" at most {room / _MM:.4g} mm fits (D sin(pi / Z))"
            )
    angle = _concrete(g.contact_angle)
    if angle is not None and not (0.0 <= angle < math.radians(MAX_CONTACT_ANGLE_DEG)):
        raise ValueError(
            f"the contact angle must lie in [0, {MAX_CONTACT_ANGLE_DEG:g}) deg, got"
            f" {math.degrees(angle):g} deg"
        )
    for label, value in (
        ("inner groove conformity", _concrete(g.inner_conformity)),
        ("outer groove conformity", _concrete(g.outer_conformity)),
    ):
        if value is not None and not (0.5 < value < 1.0):
            raise ValueError(
                f"the {label} (groove radius / ball diameter) must lie in (0.5, 1), got {value!r}"
            )
    e, nu = _concrete(g.young_modulus), _concrete(g.poisson_ratio)
    if e is not None and not (math.isfinite(e) and e > 0):
        raise ValueError(f"Young's modulus must be positive, got {e!r} Pa")
    if nu is not None and not (0.0 <= nu < 0.5):
        raise ValueError(f"Poisson's ratio must lie in [0, 0.5), got {nu!r}")


def preset(
    name: str,
    n_balls: int,
    ball_diameter: float,
    pitch_diameter: float,
    contact_angle_deg: float = 0.0,
    source: str = "",
) -> BearingGeometry:
    """A named geometry (lengths in m, contact angle in degrees), default material and
    groove conformities."""
    return BearingGeometry(
        name=name,
        n_balls=n_balls,
        ball_diameter=ball_diameter,
        pitch_diameter=pitch_diameter,
        contact_angle=math.radians(contact_angle_deg),
        source=source,
    )


_CWRU = "Case Western Reserve University bearing data center, bearing information page"

BEARINGS: dict[str, BearingGeometry] = {
    g.name: g
    for g in (
        preset("paper", 9, 8 * _MM, 39 * _MM, source="the seed paper, Table 1"),
        preset(
            "6205", 9, 0.3126 * _INCH, 1.537 * _INCH, source=f"{_CWRU}: drive-end SKF 6205-2RS JEM"
        ),
        preset(
            "6203", 8, 0.2656 * _INCH, 1.122 * _INCH, source=f"{_CWRU}: fan-end SKF 6203-2RS JEM"
        ),
        preset(
            "NTN",
            9,
            0.3126 * _INCH,
            1.537 * _INCH,
            source=(
                f"{_CWRU}: the 0.028 in drive-end faults sit in an NTN bearing equivalent to the"
                " 6205; no internal geometry of it is published, so the 6205's is used"
            ),
        ),
        preset(
            "MFPT",
            8,
            0.235 * _INCH,
            1.245 * _INCH,
            source="MFPT Society bearing fault data set: the NICE bearing of its test rig",
        ),
        preset(
            "KAt-6203",
            8,
            6.75 * _MM,
            28.55 * _MM,
            source=(
                "Paderborn University KAt bearing data set (Lessmeier et al., PHM Society"
                " European Conference 2016): the 6203 of its test rig"
            ),
        ),
        preset(
            "UER204",
            8,
            7.92 * _MM,
            34.55 * _MM,
            source=(
                "XJTU-SY bearing data sets (Wang et al., IEEE Trans. Reliability 2018): LDK UER204"
            ),
        ),
        preset(
            "ZA-2115",
            16,
            0.331 * _INCH,
            2.815 * _INCH,
            contact_angle_deg=15.17,
            source=(
                "IMS bearing data set, NASA prognostics repository (Qiu et al., J. Sound Vib."
                " 2006): Rexnord ZA-2115, one row of the double-row bearing"
            ),
        ),
    )
}
DEFAULT_BEARING = "6205"
ASSUMED_PRESETS = frozenset({"NTN"})
"""Presets whose internal geometry is not published, but assumed (their `source` says how)."""

_PRESET_KEYS = {name.lower(): name for name in BEARINGS}
GEOMETRY_FILE_SUFFIX = ".toml"


def bearing(name: str | os.PathLike | BearingGeometry = DEFAULT_BEARING) -> BearingGeometry:
    """A geometry: a preset by name (any case; `BEARINGS` lists them), a bearing file
    (`*.toml`, see `load_bearing_file`), or a `BearingGeometry` passed through."""
    if isinstance(name, BearingGeometry):
        return name
    text = os.fspath(name) if isinstance(name, str | os.PathLike) else str(name)
    key = _PRESET_KEYS.get(text.lower())
    if key is not None:
        return BEARINGS[key]
    if text.lower().endswith(GEOMETRY_FILE_SUFFIX):
        return load_bearing_file(text)
    raise ValueError(
        f"unknown bearing {text!r}: choose one of {', '.join(BEARINGS)}, or give a"
        f" {GEOMETRY_FILE_SUFFIX} bearing file"
    )


BEARING_FILE_FIELDS: dict[str, str] = {
    "name": "a name for reports (default: the file's name)",
    "balls": "number of balls Z",
    "ball_diameter_mm": "ball diameter d (mm)",
    "pitch_diameter_mm": "pitch diameter D (mm)",
    "contact_angle_deg": "contact angle (deg), default 0",
    "inner_conformity": "inner groove radius over ball diameter, default 0.52",
    "outer_conformity": "outer groove radius over ball diameter, default 0.52",
    "young_modulus_gpa": "Young's modulus of balls and races (GPa), default 208",
    "poisson_ratio": "Poisson's ratio, default 0.3",
    "source": "where the figures come from (text)",
}
"""The fields of a bearing file, with their meaning and units."""

_REQUIRED_FIELDS = ("balls", "ball_diameter_mm", "pitch_diameter_mm")


def geometry_from_dimensions(
    *,
    balls: int,
    ball_diameter_mm: float,
    pitch_diameter_mm: float,
    contact_angle_deg: float = 0.0,
    inner_conformity: float = 0.52,
    outer_conformity: float = 0.52,
    young_modulus_gpa: float = 208.0,
    poisson_ratio: float = 0.3,
    name: str = "custom",
    source: str = "",
) -> BearingGeometry:
    """A geometry from the dimensions a data sheet gives (mm, deg, GPa); ValueError naming a
    field that cannot be right."""
    if isinstance(balls, bool) or not isinstance(balls, numbers.Integral):
        raise ValueError(f"balls must be a whole number, got {balls!r}")
    values = {
        "ball_diameter_mm": ball_diameter_mm,
        "pitch_diameter_mm": pitch_diameter_mm,
        "contact_angle_deg": contact_angle_deg,
        "inner_conformity": inner_conformity,
        "outer_conformity": outer_conformity,
        "young_modulus_gpa": young_modulus_gpa,
        "poisson_ratio": poisson_ratio,
    }
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ValueError(f"{key} must be a number, got {value!r}")
    return BearingGeometry(
        name=str(name),
        n_balls=int(balls),
        ball_diameter=float(ball_diameter_mm) * _MM,
        pitch_diameter=float(pitch_diameter_mm) * _MM,
        contact_angle=math.radians(float(contact_angle_deg)),
        inner_conformity=float(inner_conformity),
        outer_conformity=float(outer_conformity),
        young_modulus=float(young_modulus_gpa) * 1e9,
        poisson_ratio=float(poisson_ratio),
        source=str(source),
    )


def load_bearing_file(path: str | os.PathLike) -> BearingGeometry:
    """The geometry a TOML bearing file describes (`BEARING_FILE_FIELDS`), e.g.::

        name = "MFPT NICE"
        balls = 8
        ball_diameter_mm = 5.969
        pitch_diameter_mm = 31.62
        contact_angle_deg = 0

    ValueError naming the file and the field for anything missing, unknown or impossible.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            table = tomllib.load(f)
    except OSError as exc:
        raise ValueError(f"bearing file {os.fspath(path)!r}: {exc.strerror or exc}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"bearing file {os.fspath(path)!r} is not valid TOML: {exc}") from None
    unknown = sorted(set(table) - set(BEARING_FILE_FIELDS))
    if unknown:
        raise ValueError(
            f"bearing file {os.fspath(path)!r}: unknown field(s) {', '.join(unknown)}; the"
            f" fields are {', '.join(BEARING_FILE_FIELDS)}"
        )
    missing = [key for key in _REQUIRED_FIELDS if key not in table]
    if missing:
        raise ValueError(f"bearing file {os.fspath(path)!r}: missing {', '.join(missing)}")
    table.setdefault("name", path.stem)
    try:
        return geometry_from_dimensions(**table)
    except ValueError as exc:
        raise ValueError(f"bearing file {os.fspath(path)!r}: {exc}") from None


class FaultFrequencies(eqx.Module):
    """Kinematic frequencies of a bearing at one shaft speed, all in Hz.

    Attributes:
        fr: shaft rotation frequency.
        ftf: fundamental train (cage) frequency, Eq. (3) over 2 pi.
        bpfo: ball pass frequency, outer race.
        bpfi: ball pass frequency, inner race.
        bsf: ball spin frequency (one revolution of a ball about its own axis; a ball defect
            strikes the races at 2 * bsf).
    """

    fr: Array
    ftf: Array
    bpfo: Array
    bpfi: Array
    bsf: Array

    def as_dict(self) -> dict[str, float]:
        """Plain floats, keys fr, ftf, bpfo, bpfi, bsf."""
        return {k: float(getattr(self, k)) for k in ("fr", "ftf", "bpfo", "bpfi", "bsf")}


def fault_frequencies(geometry: BearingGeometry, rpm: ArrayLike) -> FaultFrequencies:
    """Kinematic fault frequencies (Hz) at shaft speed `rpm` (rev/min), no slip."""
    fr = jnp.asarray(rpm) / 60.0
    ratio = geometry.diameter_ratio
    z = geometry.n_balls
    return FaultFrequencies(
        fr=fr,
        ftf=0.5 * fr * (1.0 - ratio),
        bpfo=0.5 * z * fr * (1.0 - ratio),
        bpfi=0.5 * z * fr * (1.0 + ratio),
        bsf=0.5 * fr * geometry.pitch_diameter / geometry.ball_diameter * (1.0 - ratio**2),
    )
