"""Bad LED photometry files are one-line errors naming the file and the reason when the scene is
loaded (issue 23, photometry): non-finite numbers (1e400), negative or fractional counts, absurd
intensities; and a EULUMDAT file with a symmetry and uneven C angles gives one well-defined table."""
import re

import numpy as np
import pytest

import qadasim as q
from qadasim.config import REPO_ROOT, parse_scene
from qadasim.config.photometry import MAX_VALUE, read_ldt, read_pattern

from robustkit import assert_one_line_error, bundled_scene, to_toml

IES = REPO_ROOT / "assets/patterns/ir_led_850nm_elliptical.ies"
LDT = REPO_ROOT / "assets/patterns/ir_led_850nm_asymmetric.ldt"
C_LINES = slice(42, 50)       # the 8 C angles of LDT (0-based line indices), then 7 γ and 5 × 7 values


def _scene_file(tmp_path, pattern_file):
    d = bundled_scene()
    for led in d["leds"]:
        led["pattern"] = {"type": "table", "file": str(pattern_file)}
    p = tmp_path / "s.toml"
    p.write_text(to_toml(d))
    return p


def _refused(tmp_path, cli, name, text, *needles):
    f = tmp_path / name
    f.write_text(text)
    assert_one_line_error(cli("scene", _scene_file(tmp_path, f)), "scene", name, *needles)
    with pytest.raises(q.SceneError, match=re.escape(needles[0] if needles else name)):
        read_pattern(str(f))


@pytest.mark.parametrize("old, new, needle", [
    ("100 96 85", "1e400 96 85", "'1e400' is not a finite number (candela values)"),  # named the file only
    ("1 -1 1 10 3 1 2", "1 -1 1 1e400 3 1 2", "'1e400' is not a finite number"),      # was OverflowError: int(inf)
    ("1 1 0.1", "1e400 1 0.1", "'1e400' is not a finite number"),
    ("1 -1 1 10 3 1 2", "1 -1 1 10.5 3 1 2", "vertical angles = 10.5"),                # silently truncated to 10
    ("TILT=NONE", "TILT=INCLUDE\n1\n-2", "TILT angle count = -2"),                     # was accepted
    ("100 96 85", "1e300 96 85", "absurd"),                                             # was accepted
    ("100 96 85", "1e308 1e308 1e308", "absurd"),                                       # was 'emits no power' + warnings
])
def test_bad_ies_numbers_name_file_and_value(tmp_path, cli, old, new, needle):
    text = IES.read_text()
    assert old in text
    _refused(tmp_path, cli, "bad.ies", text.replace(old, new, 1), needle)


@pytest.mark.parametrize("text", ["angle_deg,relative\n0,1e300\n45,5e299\n90,0\n",
                                  f"angle_deg,relative\n0,{10 * MAX_VALUE:g}\n90,0\n"])
def test_absurd_csv_intensities_are_refused_at_load(tmp_path, cli, text):
    # before: every LED silently 'not_emitted' at render
    _refused(tmp_path, cli, "huge.csv", text, "absurd")


def test_a_large_but_plausible_table_still_loads(tmp_path):
    # candela of a bright luminaire: well below the bound, same shape as the relative table
    f = tmp_path / "cd.csv"
    f.write_text(f"angle_deg,relative\n0,{MAX_VALUE / 10:g}\n60,{MAX_VALUE / 20:g}\n90,0\n")
    g = tmp_path / "rel.csv"
    g.write_text("angle_deg,relative\n0,1\n60,0.5\n90,0\n")
    a, b = read_pattern(str(f)), read_pattern(str(g))
    np.testing.assert_allclose(a.f / a.omega, b.f / b.omega, rtol=1e-12)


def _ldt(lines_mut) -> str:
    lines = LDT.read_text().splitlines()
    lines_mut(lines)
    return "\r\n".join(lines) + "\r\n"


def test_bad_ldt_counts_are_refused(tmp_path, cli):
    def neg_mc(L):
        L[3] = "-8"
    def inf_isym(L):
        L[2] = "1e400"
    _refused(tmp_path, cli, "neg.ldt", _ldt(neg_mc), "Mc (line 4) = -8")
    _refused(tmp_path, cli, "inf.ldt", _ldt(inf_isym), "line 3", "not a finite number")


# C angles 0 45 90 135 180 | 250 300 340 (Isym 2 stores the first Mc/2 + 1 = 5: C0…C180): C250, C300
# and C340 mirror to 110, 60 and 20°, which are not C angles of the file
MIRROR = [0, 45, 90, 135, 180, 250, 300, 340]


def _angles(angles):
    def mut(L):
        L[C_LINES] = [str(c) for c in angles]
    return mut


def test_isym2_with_uneven_c_angles_is_deterministic(tmp_path):
    # before: np.empty rows left unset (C340: no plane mirrored onto it), so powers changed from run to run
    f = tmp_path / "mirror.ldt"
    f.write_text(_ldt(_angles(MIRROR)))
    a, b = read_ldt(str(f)), read_ldt(str(f))
    assert np.all(np.isfinite(a.f))
    assert a.f.tobytes() == b.f.tobytes() and a.omega == b.omega


def test_isym2_mirror_images_against_a_hand_computed_table(tmp_path):
    # the stored C0…C180 rows are used as they are; the other planes linearly in C between the
    # stored planes around their mirror image
    f = tmp_path / "mirror.ldt"
    f.write_text(_ldt(_angles(MIRROR)))
    t = read_ldt(str(f))
    rows = np.array([[500, 480, 420, 330, 220, 110, 0], [500, 470, 400, 300, 190, 90, 0],
                     [500, 460, 380, 270, 160, 70, 0], [500, 450, 360, 250, 140, 60, 0],
                     [500, 440, 340, 230, 120, 50, 0]], float)        # the file's C0, C45, C90, C135, C180
    lerp = lambda a, b, w: (1 - w) * rows[a] + w * rows[b]
    want = np.vstack([rows, lerp(2, 3, 20 / 45), lerp(1, 2, 15 / 45), lerp(0, 1, 20 / 45)])
    np.testing.assert_allclose(np.rad2deg(t.c), MIRROR)
    np.testing.assert_allclose(t.f, want, rtol=0, atol=1e-12)
    # the even file: every mirror image is a stored plane, taken exactly
    even = read_ldt(str(LDT))
    np.testing.assert_array_equal(even.f, np.vstack([rows, rows[3:0:-1]]))


@pytest.mark.parametrize("isym, angles, needle", [
    (2, [0, 45, 90, 180, 200, 250, 300, 340], "Isym = 2 stores C0…C180, but the 5 stored planes span C0…C200"),
    (4, [0, 30, 45, 90, 180, 225, 270, 315], "Isym = 4 stores C0…C90, but the 3 stored planes span C0…C45"),
    (3, [0, 45, 90, 135, 180, 225, 260, 315], "Isym = 3 stores C270…C90, but no C270 plane"),
])
def test_c_angles_that_do_not_fit_the_symmetry_are_refused(tmp_path, cli, isym, angles, needle):
    def mut(L):
        _angles(angles)(L)
        L[2] = str(isym)
        n = {2: 5, 3: 5, 4: 3}[isym]
        del L[57 + 7 * n:]          # keep the stored rows that Isym announces
    _refused(tmp_path, cli, "sym.ldt", _ldt(mut), needle)


def test_photometry_error_is_a_scene_error_naming_the_file(tmp_path):
    f = tmp_path / "x.ies"
    f.write_text(IES.read_text().replace("100 96 85", "1e400 96 85"))
    with pytest.raises(q.SceneError, match=r"x\.ies: line 13: '1e400'"):
        parse_scene({"name": "p", "leds": [{"id": "L1", "position_m": [0, 0, 3], "code": 0,
                                              "pattern": {"type": "table", "file": str(f)}}]})
