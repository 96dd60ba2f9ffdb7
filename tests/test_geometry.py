import math

import pytest

import bearing_jax as bj


@pytest.mark.parametrize("rpm, bpfo, bpfi", [(1750.0, 104.3, 158.2), (1772.0, 105.6, 160.2)])
def test_paper_frequency_table(rpm, bpfo, bpfi):
    # The seed paper's Section 3 values, quoted to 0.1 Hz.
    f = bj.fault_frequencies(bj.bearing("paper"), rpm)
    assert round(float(f.bpfo), 1) == bpfo
    assert round(float(f.bpfi), 1) == bpfi


def test_6205_orders_match_cwru():
    # CWRU's published orders of shaft speed for the drive-end 6205.
    f = bj.fault_frequencies(bj.bearing("6205"), 60.0)
    assert float(f.bpfi) == pytest.approx(5.4152, abs=2e-3)
    assert float(f.bpfo) == pytest.approx(3.5848, abs=2e-3)
    assert float(f.ftf) == pytest.approx(0.39828, abs=2e-4)
    assert float(f.bsf) == pytest.approx(2.357, abs=2e-3)


def test_6203_orders_match_cwru():
    f = bj.fault_frequencies(bj.bearing("6203"), 60.0)
    assert float(f.bpfi) == pytest.approx(4.9469, abs=3e-3)
    assert float(f.bpfo) == pytest.approx(3.0530, abs=3e-3)
    assert float(f.ftf) == pytest.approx(0.3817, abs=3e-4)
    # CWRU quotes 1.9995; the nominal 0.2656 / 1.122 in geometry gives 1.9938.
    assert float(f.bsf) == pytest.approx(1.9995, abs=7e-3)


def test_kinematic_identities_any_angle():
    g = bj.BearingGeometry(
        name="t",
        n_balls=9,
        ball_diameter=8e-3,
        pitch_diameter=39e-3,
        contact_angle=math.radians(15),
    )
    f = bj.fault_frequencies(g, 1800.0)
    # BPFO + BPFI = Z fr, and BPFO = Z * FTF, whatever the contact angle.
    assert float(f.bpfo + f.bpfi) == pytest.approx(9 * 30.0)
    assert float(f.bpfo) == pytest.approx(9 * float(f.ftf))
    flat = bj.fault_frequencies(bj.bearing("paper"), 1800.0)
    assert float(f.bpfo) > float(flat.bpfo)  # a contact angle shortens d cos(a)


def test_unknown_bearing():
    with pytest.raises(ValueError, match="unknown bearing"):
        bj.bearing("6206")


@pytest.mark.parametrize(
    "name, shaft_hz, expected",
    [
        # Fault frequencies the data sets' own documents quote (Hz).
        ("MFPT", 25.0, {"bpfo": 81.125, "bpfi": 118.875}),  # MFPT data set description
        ("ZA-2115", 2000.0 / 60.0, {"bpfo": 236.4, "bpfi": 296.9, "bsf": 139.9}),  # Qiu 2006
        ("UER204", 35.0, {"bpfo": 107.91, "bpfi": 172.09}),  # XJTU-SY tutorial, 35 Hz
    ],
)
def test_presets_match_published_frequencies(name, shaft_hz, expected):
    f = bj.fault_frequencies(bj.bearing(name), 60.0 * shaft_hz).as_dict()
    for key, hz in expected.items():
        assert f[key] == pytest.approx(hz, rel=2e-3), key


def test_every_preset_names_its_source_and_reads_back():
    for name, g in bj.BEARINGS.items():
        assert g.name == name and g.source
        assert bj.bearing(name.lower()) is g
        sheet = g.as_dict()
        back = bj.geometry_from_dimensions(
            **{k: v for k, v in sheet.items() if k not in ("name", "source")}
        )
        assert back.n_balls == g.n_balls
        assert float(back.ball_diameter) == pytest.approx(float(g.ball_diameter), rel=1e-12)
        assert float(back.contact_angle) == pytest.approx(float(g.contact_angle), abs=1e-12)


@pytest.mark.parametrize(
    "dims, words",
    [
        (dict(balls=2, ball_diameter_mm=5.0, pitch_diameter_mm=30.0), "at least 3 balls"),
        (dict(balls=8, ball_diameter_mm=31.0, pitch_diameter_mm=30.0), "below the pitch"),
        # Z d >= pi D: 20 balls of 5 mm need more than a 30 mm pitch circle.
        (dict(balls=20, ball_diameter_mm=5.0, pitch_diameter_mm=30.0), "overlap"),
        # Z d < pi D but neighbours still touch: D sin(pi / Z) = 11.48 mm < 11.6 mm.
        (dict(balls=8, ball_diameter_mm=11.6, pitch_diameter_mm=30.0), "overlap"),
        (
            dict(balls=8, ball_diameter_mm=5.0, pitch_diameter_mm=30.0, contact_angle_deg=45.0),
            "contact angle",
        ),
        (
            dict(balls=8, ball_diameter_mm=5.0, pitch_diameter_mm=30.0, contact_angle_deg=-1.0),
            "contact angle",
        ),
        (dict(balls=8, ball_diameter_mm=-5.0, pitch_diameter_mm=30.0), "positive length"),
        (
            dict(balls=8, ball_diameter_mm=5.0, pitch_diameter_mm=30.0, inner_conformity=0.5),
            "conformity",
        ),
        (dict(balls=8.5, ball_diameter_mm=5.0, pitch_diameter_mm=30.0), "whole number"),
    ],
)
def test_impossible_geometry_is_refused(dims, words):
    with pytest.raises(ValueError, match=words):
        bj.geometry_from_dimensions(**dims)


def test_geometry_checks_leave_traced_fields_alone():
    import jax

    def bpfo(d):
        g = bj.BearingGeometry(name="t", n_balls=9, ball_diameter=d, pitch_diameter=39e-3)
        return bj.fault_frequencies(g, 1750.0).bpfo

    assert float(jax.jit(bpfo)(8e-3)) == pytest.approx(float(bpfo(8e-3)), rel=1e-12)
    assert float(jax.grad(bpfo)(8e-3)) < 0.0  # a larger ball, a lower BPFO


def test_bearing_file(tmp_path):
    path = tmp_path / "nice.toml"
    path.write_text(
        'name = "nice"\nballs = 8\nball_diameter_mm = 5.969\npitch_diameter_mm = 31.623\n'
    )
    g = bj.bearing(path)
    assert (g.name, g.n_balls) == ("nice", 8)
    f, ref = bj.fault_frequencies(g, 1500.0), bj.fault_frequencies(bj.bearing("MFPT"), 1500.0)
    assert float(f.bpfo) == pytest.approx(float(ref.bpfo), rel=1e-4)
    assert bj.bearing(str(path)).as_dict() == g.as_dict()

    bad = tmp_path / "bad.toml"
    for text, words in [
        ("balls = 8\nball_diameter_mm = 6\n", "missing pitch_diameter_mm"),
        ("balls = 8\nball_diameter_mm = 6\npitch_diameter_mm = 30\nrollers = 2\n", "rollers"),
        ("balls = 8\nball_diameter_mm = 6\npitch_diameter_mm = 3\n", "below the pitch"),
        ("balls = [8\n", "not valid TOML"),
        ('balls = 8\nball_diameter_mm = "6"\npitch_diameter_mm = 30\n', "must be a number"),
    ]:
        bad.write_text(text)
        with pytest.raises(ValueError, match=words) as info:
            bj.bearing(bad)
        assert "bad.toml" in str(info.value)
    with pytest.raises(ValueError, match="No such file"):
        bj.bearing(tmp_path / "absent.toml")
