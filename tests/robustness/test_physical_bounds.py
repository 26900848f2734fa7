"""Physics outside the possible is refused when a scene is loaded (issue 23, item 1), in one line
naming the key and the reason, before any work: a photodiode responsivity above the quantum limit
R ≤ λ·q/(h·c), a front-end temperature outside 1 … 1000 K, a calibration height below 0.05 mm and
a focal scale outside 0.1 … 10. Every bundled scene still loads."""
import pytest

from qadasim.config import load_scene, parse_scene
from qadasim.errors import SceneError, one_line

from robustkit import REPO_ROOT, assert_one_line_error, bundled_scene, set_key, to_toml

# CODATA 2018 exact constants: the quantum limit of responsivity is q·λ/(h·c) (one electron per photon)
H, C, Q = 6.62607015e-34, 299792458.0, 1.602176634e-19


def quantum_limit_a_per_w(wavelength_nm: float) -> float:
    return Q * wavelength_nm * 1e-9 / (H * C)


def _err(d) -> str:
    with pytest.raises(SceneError) as e:
        parse_scene(d)
    return one_line(str(e.value))


@pytest.mark.parametrize("name, key", [("aparicio2021", "receiver.diode.responsivity_a_per_w"),
                                       ("photodiode-room", "receiver.responsivity_a_per_w")])
def test_responsivity_above_quantum_limit(name, key):
    d = bundled_scene(name)
    lam = max(l.get("wavelength_nm", 940.0) for l in d["leds"])
    limit = quantum_limit_a_per_w(lam)
    parse_scene(set_key(bundled_scene(name), key, 0.999 * limit))          # just below: a perfect diode
    msg = _err(set_key(d, key, 1.001 * limit))
    assert key in msg and "quantum limit" in msg and f"{limit:.4g}" in msg, msg


def test_quantum_limit_follows_the_longest_wavelength():
    """Two LEDs, 850 and 940 nm: the limit is the 940 nm one (the diode sees both)."""
    d = bundled_scene()
    d["leds"][0]["wavelength_nm"] = 850.0
    for l in d["leds"][1:]:
        l["wavelength_nm"] = 940.0
    r = 0.5 * (quantum_limit_a_per_w(850.0) + quantum_limit_a_per_w(940.0))   # above 850's, below 940's
    parse_scene(set_key(d, "receiver.diode.responsivity_a_per_w", r))
    for l in d["leds"]:
        l["wavelength_nm"] = 850.0
    assert "quantum limit" in _err(d)


@pytest.mark.parametrize("key, value, needle", [
    ("signal.noise.temperature_k", 0.5, "1 … 1000 K"),
    ("signal.noise.temperature_k", 1e-9, "1 … 1000 K"),
    ("signal.noise.temperature_k", 1500.0, "1 … 1000 K"),
    ("calibration.height_mm", 2.55e-3, "0.05 mm"),       # 2.55 µm written in mm
    ("calibration.focal_scale", 1e6, "0.1 … 10"),
    ("calibration.focal_scale", 0.01, "0.1 … 10"),
])
def test_implausible_values(key, value, needle):
    msg = _err(set_key(bundled_scene(), key, value))
    assert f"{key}: " in msg and needle in msg and "\n" not in msg, msg


@pytest.mark.parametrize("key, value", [("signal.noise.temperature_k", 1.0), ("signal.noise.temperature_k", 1000.0),
                                        ("signal.noise.temperature_k", 77.0), ("calibration.height_mm", 0.05),
                                        ("calibration.focal_scale", 0.1), ("calibration.focal_scale", 10.0)])
def test_bounds_are_inclusive(key, value):
    parse_scene(set_key(bundled_scene(), key, value))


def test_cli_refuses_before_work(cli, tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(to_toml(set_key(bundled_scene(), "calibration.focal_scale", 1e6)))
    assert_one_line_error(cli("validate", p, "--quick", "--out", tmp_path / "o"), "validate", "calibration.focal_scale")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("path", sorted((REPO_ROOT / "scenes").glob("*.toml")), ids=lambda p: p.stem)
def test_bundled_scenes_load(path):
    load_scene(path)
