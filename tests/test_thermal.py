"""Temperature profiles: the resonance law, interpolation, warnings and the CSV parser's errors."""

import warnings

import pytest

from resotrack import thermal
from resotrack.thermal import ProfileError, ProfileWarning


def test_resonance_law():
    assert thermal.omega_r_at(30.0) == pytest.approx(72788.728864, abs=1e-9)
    assert thermal.omega_r_at(70.0) == pytest.approx(72748.728864)
    assert thermal.omega_r_at(-10.0) == pytest.approx(72828.728864)


def test_full_cycle_and_interpolation():
    p = thermal.full_cycle()
    assert p.duration_s == pytest.approx(30 + 3200)
    assert p.max_rate() == pytest.approx(0.05)
    assert p.temperature(30 + 400) == pytest.approx(50.0)
    assert p.temperature(1e9) == pytest.approx(30.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert p.check() == []


def test_out_of_spec_profiles_warn():
    fast = thermal.through([30.0, 40.0], rate=0.5)
    hot = thermal.constant(90.0, 10.0)
    with pytest.warns(ProfileWarning, match="rate"):
        fast.check()
    with pytest.warns(ProfileWarning, match="range"):
        hot.check()


def write(tmp_path, text):
    p = tmp_path / "profile.csv"
    p.write_text(text)
    return p


def test_csv_round_trip(tmp_path):
    p = thermal.read_csv(write(tmp_path, "time_s,temperature_c\n0,30\n100,35\n\n200,35\n"))
    assert p.times_s == (0.0, 100.0, 200.0)
    assert p.temperature(50.0) == pytest.approx(32.5)
    assert p.omega_r(150.0) == pytest.approx(72788.728864 - 5)


@pytest.mark.parametrize(
    "text, match",
    [
        ("", "line 1.*empty"),
        ("time,temp\n0,30\n1,31\n", "line 1.*header"),
        ("time_s,temperature_c\n0,30\n10,abc\n", "line 3.*not a number"),
        ("time_s,temperature_c\n0,30\n10\n", "line 3.*2 fields"),
        ("time_s,temperature_c\n0,30\n10,31\n5,32\n", "line 4.*not after"),
        ("time_s,temperature_c\n1,30\n10,31\n", "line 2.*first time"),
        ("time_s,temperature_c\n0,30\n10,nan\n", "line 3.*finite"),
        ("time_s,temperature_c\n0,30\n", "at least two"),
    ],
)
def test_csv_errors_name_the_line(tmp_path, text, match):
    with pytest.raises(ProfileError, match=match):
        thermal.read_csv(write(tmp_path, text))


def test_missing_file(tmp_path):
    with pytest.raises(ProfileError, match="cannot read"):
        thermal.read_csv(tmp_path / "nope.csv")
