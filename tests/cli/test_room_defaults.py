"""A room scene is rendered with its room unless asked otherwise, and every text output names the
engine and the reflections it includes (issue 22, point 4)."""
import json

import pytest

import qadasim as q
from qadasim.cli import main
from qadasim.config import REPO_ROOT
from qadasim.engines import resolve_engine


def test_auto_picks_the_engine_that_sees_the_room():
    assert resolve_engine("auto", q.load_scene("aparicio2021")) == "analytic"          # free space
    room = q.load_scene("aparicio2021-room")
    assert resolve_engine("auto", room) == "hybrid"                                   # a diffuse box: probes
    cab = REPO_ROOT / "assets" / "furniture" / "cabinet.obj"
    furnished = room.replace("room.meshes", [{"file": str(cab), "translate_m": [-0.9, 0.5, 0.0]}])
    assert resolve_engine("auto", furnished) == "raytrace"                            # probes cannot: meshes
    assert resolve_engine("raytrace", q.load_scene("aparicio2021")) == "raytrace"     # a name stays itself


def test_text_outputs_name_the_engine_and_a_room_left_out(capsys):
    assert main(["locate", "aparicio2021", "--pose", "0.3", "0.2", "0", "0", "0", "10"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("engine analytic") and "room" not in first
    assert main(["render", "aparicio2021-room", "--pose", "0.3", "0.2", "0", "0", "0", "10", "--engine", "analytic"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("engine analytic") and "leaves out" in first and "--engine auto" in first


def test_poses_outside_the_room_never_reach_the_engine(capsys):
    # the default engine in this room is the hybrid one; its probes cover the room only, and a pose
    # outside it is flagged, not refused (nor are probes built for it)
    assert main(["render", "aparicio2021-room", "--pose", "5", "5", "0", "0", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["engine"] == "hybrid"
    assert {l["status"] for l in out["poses"][0]["leds"]} == {"outside_room"}
    assert all(sum(l["power_w"]) == 0 for l in out["poses"][0]["leds"])


def test_a_study_without_an_engine_table_sees_its_room(tmp_path):
    from qadasim.study import load_study

    f = tmp_path / "s.toml"
    f.write_text('name = "s"\nscene = "aparicio2021-room"\nrealizations = 2\n[poses]\npoints_m = [[0, 0, 0.01]]\n')
    st, *_ = load_study(f)
    assert st.engine.name == "hybrid"
    f.write_text(f.read_text().replace('"aparicio2021-room"', '"aparicio2021"'))
    assert load_study(f)[0].engine.name == "analytic"
    f.write_text(f.read_text() + '[engine]\nsamples = 4096\n')           # options of the auto-picked engine
    with pytest.raises(q.StudyError, match="samples"):
        load_study(f)
