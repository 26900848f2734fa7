"""Inputs the ray tracer used to meet deep inside (found by tests/robustness/test_fuzz_engines.py):
each a one-line error before any work."""
import numpy as np
import pytest

import qadasim as q
from qadasim.errors import InputError, OptionsError, ResourceError, SceneError

pytestmark = pytest.mark.raytrace
POSE = np.array([[0.3, 0.2, 0.0, 0.0, 0.0, 0.5]])


@pytest.mark.parametrize("name", ["aparicio2021", "photodiode-room"])
def test_no_poses(backend, name):
    # was: 'zero-size array to reduction operation maximum' / ZeroDivisionError in the multipath tracer
    with pytest.raises(InputError, match="poses: none given"):
        q.render(name, np.zeros((0, 6)), engine="raytrace", samples=8, paths=16, replicas=2)


def test_delay_bins_beyond_drjit(backend):
    # was: Dr.Jit's 'tried to create an array with 966815637504 entries' (the photons' CIR, one per sub-lane)
    with pytest.raises(ResourceError, match="cir_bin_s: .* beyond Dr.Jit's 2\\^32"):
        q.render("photodiode-room", POSE, engine="raytrace", paths=16, replicas=2, cir_bin_s=1e-15)


@pytest.mark.parametrize("scale", ["1e30", "nan"])
def test_xml_room_of_absurd_size(backend, tmp_path, scale):
    # was: 'Maximum allowed dimension exceeded' / 'cannot convert float NaN to integer' from the delay bins
    (tmp_path / "room.xml").write_text(
        "<scene version='3.0.0'><shape type='cube'><transform name='to_world'>"
        f"<scale x='1' y='1' z='{scale}'/></transform><bsdf type='twosided'><bsdf type='diffuse'>"
        "<float name='reflectance' value='0.8'/></bsdf></bsdf></shape></scene>")
    d = q.load_scene("aparicio2021-room").model_dump(mode="json")
    d["room"] = {"kind": "xml", "xml": str(tmp_path / "room.xml")}
    sc = q.config.parse_scene(d)
    with pytest.raises(SceneError, match="room: .*room.xml spans"):
        q.render(sc, POSE, engine="raytrace", samples=8, paths=16, replicas=2, bounces=0)


@pytest.mark.parametrize("bad", [42, None, "", [1]])
def test_scene_and_engine_of_the_wrong_type(bad):
    with pytest.raises(SceneError, match="scene: a Scene, a TOML path or a bundled name"):
        q.render(bad, POSE)
    with pytest.raises(OptionsError, match="engine: a name"):
        q.render("aparicio2021", POSE, engine=[bad])
