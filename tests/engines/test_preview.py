"""Preview: the labels sit on what the camera sees, one pair of pictures per pose, direct and
reflected light apart."""
import numpy as np
import pytest

import qadasim as q
from qadasim.cli import main

pytestmark = pytest.mark.raytrace


def test_labels_land_on_the_glowing_leds(backend):
    from qadasim.engines.raytrace.preview import room_image

    sc = q.load_scene("aparicio2021-room")
    im = room_image(sc, [0.5, 0.5, 0.01, 0, 0, 0.5], width=240, height=180, spp=16)
    hot = np.percentile(im.image, 97)
    for lid in sc.led_ids:                     # the LED markers glow: bright pixels around each label
        u, v = im.labels[lid]
        win = im.image[int(v) - 3:int(v) + 4, int(u) - 3:int(u) + 4]
        assert win.max() > hot, lid
    u, v = im.labels["receiver"]
    assert 0 < u < 240 and 0 < v < 180 and im.denoised


@pytest.mark.slow
def test_one_pair_of_pictures_per_pose(backend, tmp_path):
    from qadasim.report.preview import write_preview

    files = write_preview("aparicio2021-room", [[0.5, 0.5, 0.01, 0, 0, 0.5], [0, 0, 0.01, 0, 0, 0]], tmp_path,
                          bounces=1, samples=2048, size=(160, 120), spp=4, map_samples=1 << 12)
    assert [f.name for f in files] == ["aparicio2021-room_p0_room.png", "aparicio2021-room_p0_diode.png",
                                       "aparicio2021-room_p1_room.png", "aparicio2021-room_p1_diode.png"]
    assert all(f.stat().st_size > 5000 for f in files)


def test_preview_cli_rejects_negative_bounces(tmp_path, capsys):
    assert main(["preview", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0", "--bounces", "-1",
                 "--out", str(tmp_path)]) == 2
    assert "--bounces" in capsys.readouterr().err
