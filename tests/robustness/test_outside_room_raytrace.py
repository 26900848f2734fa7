"""A receiver outside the room or under its floor is flagged by the ray tracer too (issue 15,
group 11): the flag is applied by :func:`qadasim.render` whatever the engine."""
import numpy as np
import pytest

import qadasim as q
from qadasim.channel import STATUS_CODE


@pytest.mark.raytrace
def test_raytraced_receiver_outside_the_room(backend):
    room = q.load_scene("aparicio2021-room")          # the box [−1, 1] × [−1, 1] × [0, 3.4] m
    poses = [[5.0, 5.0, 0.0, 0, 0, 0], [0.0, 0.0, -0.2, 0, 0, 0], [0.2, 0.1, 0.0, 0, 0, 0]]
    r = q.render(room, poses, engine="raytrace", samples=1024, bounces=0, seed=1)
    assert (r.status[:2] == STATUS_CODE["outside_room"]).all()
    assert r.ok[2].all() and np.all(r.power_w[2].sum(-1) > 0)
    e = q.locate(room, poses, response=r, algorithm="lm")
    assert not e.ok[:2].any() and "outside_room" in e.reason[0, 0]
