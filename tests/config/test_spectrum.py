"""Spectral responsivity (issue 20 part 5): LED spectra × the diode's responsivity curve give each
LED's responsivity and the ambient's, against truths that do not use the integrator: symmetry, a
narrow line, the curve's own formula by hand, and bitwise equality with the single number."""
import importlib.util
import math

import numpy as np
import pytest

from qadasim.cli import main
from qadasim.config import REPO_ROOT, load_scene
from qadasim.config.spectrum import CURVES, FlatSpectrum, GaussianSpectrum, effective_responsivity
from qadasim.engines import render
from qadasim.signal import measure
from qadasim.signal.channel import ambient_current_a

POSES = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.3, -0.2, 0.0, 0.1, -0.05, 0.2], [-0.4, 0.5, 0.2, 0.0, 0.08, -0.3]])


def _csv(path, head, rows):
    path.write_text(head + "\n" + "".join(f"{a!r},{b!r}\n" for a, b in rows))
    return str(path)


@pytest.fixture
def linear(tmp_path):
    """R = 0.1 + 5e-4 (λ − 600 nm) A/W on 600–1200 nm (below the quantum limit throughout)."""
    return _csv(tmp_path / "linear.csv", "nm,a_per_w", [(600.0, 0.1), (1200.0, 0.4)])


def _lin(nm):
    return 0.1 + 5e-4 * (nm - 600.0)


def test_gaussian_on_a_linear_curve_gives_the_peak_value(linear):
    # S symmetric about the peak, R linear: ∫ S R / ∫ S = R(peak)
    for peak, fwhm in ((900.0, 50.0), (760.0, 30.0), (1000.0, 60.0)):
        got = effective_responsivity(GaussianSpectrum(fwhm_nm=fwhm), linear, peak)
        assert got == pytest.approx(_lin(peak), rel=1e-12)


def test_flat_and_triangle_tables_on_a_linear_curve(linear, tmp_path):
    assert effective_responsivity(FlatSpectrum(low_nm=700.0, high_nm=1100.0), linear) == pytest.approx(_lin(900.0),
                                                                                                    rel=1e-13)
    sc = load_scene("aparicio2021").replace({
        "receiver.diode.responsivity_curve": linear, "leds[0].wavelength_nm": 900.0,
        "leds[0].spectrum": {"type": "table", "file": _csv(tmp_path / "tri.csv", "nm,relative",
                                                           [(800.0, 0.0), (900.0, 1.0), (1000.0, 0.0)])},
        # asymmetric: S = (λ − 800)/100 on 800–900: ∫ S R / ∫ S = R at the centroid 866.67 nm
        "leds[1].wavelength_nm": 880.0,
        "leds[1].spectrum": {"type": "table", "file": _csv(tmp_path / "ramp.csv", "nm,relative",
                                                           [(800.0, 0.0), (900.0, 1.0)])}})
    assert sc.led_responsivity[0] == pytest.approx(_lin(900.0), rel=1e-13)
    assert sc.led_responsivity[1] == pytest.approx(_lin(800.0 + 200.0 / 3), rel=1e-13)
    assert sc.led_responsivity[2] == pytest.approx(_lin(940.0), rel=1e-15)     # no spectrum: the line


def test_a_narrow_line_gives_the_curve_at_its_peak():
    x, y = np.loadtxt(CURVES["si-pin"], delimiter=",", comments="#", skiprows=11).T
    for peak in (853.0, 905.0, 943.0, 1013.0):              # between rows (at a row the curve's kink: ~1e-6)
        want = float(np.interp(peak, x, y))
        got = effective_responsivity(GaussianSpectrum(fwhm_nm=0.01), "si-pin", peak)
        assert got == pytest.approx(want, rel=1e-10)


def _by_hand(nm):
    """The bundled curve's formula at ``nm`` from its header's assumptions, α after Green (2008) as
    tabulated in scripts/si_responsivity.py, log-interpolated by hand."""
    alpha = {850: 535.0, 900: 306.0, 950: 157.0}               # [1/cm]
    if nm in alpha:
        a = alpha[nm]
    else:                                                      # 940 nm: 4/5 of the way from 900 to 950 in ln α
        a = math.exp(math.log(306.0) + 0.8 * (math.log(157.0) - math.log(306.0)))
    eta = 0.95 * (math.exp(-a * 1e2 * 0.1e-6) - math.exp(-a * 1e2 * 100e-6))
    return eta * nm / 1239.84198


def test_850_vs_940_through_the_bundled_curve():
    sc = load_scene("aparicio2021").replace({"receiver.diode.responsivity_curve": "si-pin",
                                             "leds[0].wavelength_nm": 850.0})
    r = sc.led_responsivity
    assert r[0] == pytest.approx(_by_hand(850), abs=1e-5) and r[1] == pytest.approx(_by_hand(940), abs=1e-5)
    assert r[0] / r[1] == pytest.approx(_by_hand(850) / _by_hand(940), rel=3e-5)   # CSV has 5 decimals
    assert r[0] / r[1] == pytest.approx(1.076, abs=1e-3)
    assert np.all(r[1:] == r[1])


def test_each_led_gets_its_own_responsivity_in_every_current():
    sc = load_scene("aparicio2021").replace({
        "receiver.diode.responsivity_curve": "si-pin", "leds[0].wavelength_nm": 850.0,
        "leds[1].spectrum": {"type": "gaussian", "fwhm_nm": 40.0}, "leds[2].wavelength_nm": 880.0})
    resp = render(sc, POSES)
    with np.errstate(invalid="ignore"):
        ratio = resp.current_a / resp.power_w
    for k in range(4):
        assert np.allclose(ratio[:, k][resp.power_w[:, k] > 0], sc.led_responsivity[k], rtol=1e-15)
    assert len(set(sc.led_responsivity.tolist())) == 4


def test_a_constant_curve_and_lines_are_bitwise_the_single_number():
    base = load_scene("aparicio2021")
    sc = base.replace("receiver.diode.responsivity_curve", str(REPO_ROOT / "tests/config/data/flat_0p6.csv"))
    assert sc.receiver.diode.responsivity_a_per_w is None
    assert np.all(sc.led_responsivity == 0.6)
    a, b = render(base, POSES), render(sc, POSES)
    assert a.current_a.tobytes() == b.current_a.tobytes()
    ma, mb = measure(a, base, realizations=2, seed=3), measure(b, sc, realizations=2, seed=3)
    assert ma.px.tobytes() == mb.px.tobytes() and ma.py.tobytes() == mb.py.tobytes()


def test_no_curve_is_the_single_number():
    for name in ("aparicio2021", "photodiode-room"):
        sc = load_scene(name)
        d = sc.receiver.diode if sc.receiver.type == "qada" else sc.receiver
        assert d.responsivity_curve is None
        assert np.all(sc.led_responsivity == d.responsivity_a_per_w)
        assert sc.ambient_responsivity == d.responsivity_a_per_w


def test_the_ambient_gets_its_own_spectrum(linear):
    sc = load_scene("aparicio2021").replace({"receiver.diode.responsivity_curve": linear,
                                             "signal.noise.ambient_w_m2": 2.0,
                                             "signal.noise.ambient_spectrum": {"type": "flat", "low_nm": 700.0,
                                                                               "high_nm": 900.0}})
    assert sc.ambient_responsivity == pytest.approx(_lin(800.0), rel=1e-13)
    area = sc.receiver.aperture.open_area
    assert ambient_current_a(sc, sc.signal, 4) == pytest.approx(_lin(800.0) * 2.0 * area / 4, rel=1e-13)
    # default: flat 400–1100 nm through the bundled curve (its mean over the band, hand trapezoid)
    si = load_scene("aparicio2021").replace("receiver.diode.responsivity_curve", "si-pin")
    x, y = np.loadtxt(CURVES["si-pin"], delimiter=",", comments="#", skiprows=11).T
    band = (x >= 400) & (x <= 1100)
    assert si.ambient_responsivity == pytest.approx(np.trapezoid(y[band], x[band]) / 700.0, rel=1e-12)


def test_replace_switches_between_the_number_and_the_curve():
    sc = load_scene("aparicio2021").replace("receiver.diode.responsivity_curve", "si-pin")
    assert sc.receiver.diode.responsivity_a_per_w is None
    back = sc.replace("receiver.diode.responsivity_a_per_w", 0.5)
    assert back.receiver.diode.responsivity_curve is None and np.all(back.led_responsivity == 0.5)
    again = type(sc).model_validate(sc.model_dump(mode="json"))      # a dumped curve scene reloads
    assert again.receiver.diode.responsivity_curve == "si-pin"


def test_the_bundled_curve_is_its_script_and_below_the_quantum_limit():
    spec = importlib.util.spec_from_file_location("si_responsivity", REPO_ROOT / "scripts" / "si_responsivity.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert CURVES["si-pin"].read_text() == mod.text()
    x, y = np.loadtxt(CURVES["si-pin"], delimiter=",", comments="#", skiprows=11).T
    assert np.all(y < x / 1239.84198) and np.all(y >= 0)
    assert 0.55 < np.interp(940.0, x, y) < 0.65       # the bundled scenes' 0.6 A/W at 940 nm, within its assumptions


# --------------------------------------------------------------------------- bad input: one line, exit 2
SPEC = '''
name = "spec"
[[leds]]
id = "L1"
position_m = [0.6, 0.6, 3.4]
code = 0
wavelength_nm = 850.0
{spectrum}
[receiver]
type = "qada"
[receiver.diode]
{diode}
[signal.noise]
{noise}
'''


@pytest.mark.parametrize("spectrum, diode, noise, file, needle", [
    ('spectrum = { type = "table", file = "s.csv" }', 'responsivity_curve = "si-pin"', "",
     "nm,relative\n800,0\n850,1\n840,0.5\n", "leds[0].spectrum.file"),             # not ascending
    ('spectrum = { type = "table", file = "s.csv" }', 'responsivity_curve = "si-pin"', "",
     "nm,relative\n800,0\n850,nan\n", "leds[0].spectrum.file"),                    # not finite
    ('spectrum = { type = "table", file = "s.csv" }', 'responsivity_curve = "si-pin"', "",
     "nm,relative\n0.8,0\n0.85,1\n", "leds[0].spectrum.file"),                     # µm, not nm
    ('spectrum = { type = "table", file = "s.csv" }', 'responsivity_curve = "si-pin"', "",
     "nm,relative\n800,-1\n850,1\n", "leds[0].spectrum.file"),                     # negative
    ('spectrum = { type = "table", file = "s.csv" }', 'responsivity_curve = "si-pin"', "",
     "nm,relative\n940,1\n960,1\n", "leds[0].wavelength_nm"),                      # 850 nm beside a 950 nm table
    ('spectrum = { type = "gaussian", fwhm_nm = 0.0 }', 'responsivity_curve = "si-pin"', "", None,
     "leds[0].spectrum.fwhm_nm"),
    ('spectrum = { type = "gaussian", fwhm_nm = 600.0 }', 'responsivity_curve = "si-pin"', "", None,
     "leds[0].spectrum.fwhm_nm"),
    ('spectrum = { type = "gaussian", fwhm_nm = 40.0, peak_nm = 900.0 }', 'responsivity_curve = "si-pin"', "", None,
     "leds[0].spectrum.peak_nm"),
    ("", 'responsivity_curve = "c.csv"', "", "nm,a_per_w\n800,0.5\n900,0.9\n",
     "receiver.diode.responsivity_curve"),                                         # above the quantum limit
    ("", 'responsivity_curve = "c.csv"', "", "nm,a_per_w\n900,0.5\n1000,0.5\n",
     "leds[0].wavelength_nm"),                                                     # the line beyond the curve
    ('spectrum = { type = "gaussian", fwhm_nm = 40.0 }', 'responsivity_curve = "c.csv"', "",
     "nm,a_per_w\n800,0.5\n900,0.5\n", "leds[0].spectrum"),                       # the spectrum beyond it
    ("", 'responsivity_curve = "si-pni"', "", None, "receiver.diode.responsivity_curve"),
    ("", 'responsivity_curve = "si-pin"\nresponsivity_a_per_w = 0.6', "", None,
     "receiver.diode.responsivity_a_per_w"),                                       # both
    ("", 'responsivity_curve = "si-pin"', 'ambient_spectrum = { type = "gaussian", fwhm_nm = 50.0 }', None,
     "signal.noise.ambient_spectrum.peak_nm"),
    ("", 'responsivity_curve = "si-pin"', 'ambient_spectrum = { type = "flat", low_nm = 900.0, high_nm = 800.0 }',
     None, "signal.noise.ambient_spectrum.high_nm"),
    ("", 'responsivity_curve = "c.csv"', 'ambient_w_m2 = 1.0\nambient_spectrum = { type = "flat", low_nm = 700.0, '
     'high_nm = 900.0 }', "nm,a_per_w\n800,0.5\n900,0.5\n", "signal.noise.ambient_spectrum"),   # ambient beyond the curve
])
def test_bad_spectra_and_curves_are_one_line_errors(tmp_path, capsys, spectrum, diode, noise, file, needle):
    if file is not None:
        (tmp_path / ("s.csv" if "s.csv" in spectrum else "c.csv")).write_text(file)
    p = tmp_path / "scene.toml"
    p.write_text(SPEC.format(spectrum=spectrum, diode=diode, noise=noise))
    try:
        code = main(["scene", str(p)])
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("qadasim scene: error: "), err
    assert f": invalid scene: {needle}:" in err[0], err[0]


@pytest.mark.parametrize("hardware", ["ideal", "aparicio2021"])
def test_the_delay_profile_path_gives_each_led_its_responsivity(hardware):
    # one delay bin of 1 ps holding all the power: the CIR path must give the DC path's amplitudes,
    # LED by LED (a responsivity on the wrong axis would not)
    import dataclasses

    sc = load_scene("aparicio2021").replace({
        "receiver.diode.responsivity_curve": "si-pin", "leds[0].wavelength_nm": 850.0, "leds[2].wavelength_nm": 1000.0,
        "leds[1].spectrum": {"type": "gaussian", "fwhm_nm": 40.0}, "signal.noise.mode": "none",
        "signal.hardware.profile": hardware, "signal.gain": "fixed", "signal.gain_v_per_a": 1e5,
        "signal.adc.enabled": False})
    r = render(sc, POSES)
    r = dataclasses.replace(r, cir_w=r.power_w[..., None], cir_bin_s=1e-12)
    dc = measure(r, sc.replace("signal.channel", "dc"))
    cir = measure(r, sc.replace("signal.channel", "cir"))
    assert np.isfinite(dc.amplitude).all()
    assert np.allclose(cir.amplitude, dc.amplitude, rtol=1e-6, atol=0)
    half = sc.replace({"signal.channel": "dc", "receiver.diode.responsivity_a_per_w": 0.5})
    plain = measure(render(half, POSES), half)
    assert np.allclose(dc.amplitude / plain.amplitude, sc.led_responsivity / 0.5, rtol=1e-6)
