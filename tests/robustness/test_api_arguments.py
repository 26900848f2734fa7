"""The Python API refuses unknown or inapplicable keyword arguments and non-integral counts, naming
the argument (issue 15, group 12): a TypeError for a wrong type or an unknown name, a ValueError for
a value out of range (both :class:`qadasim.InputError`, so the command line reports them)."""
import numpy as np
import pytest

import qadasim as q
from qadasim.signal import measure
from qadasim.study import run_study

SC = q.load_scene("aparicio2021")
P = [[0.3, 0.2, 0.0, 0.0, 0.0, 0.5]]


@pytest.mark.parametrize("call, exc, name", [
    (lambda: q.render(SC, P, bogus=1), TypeError, "bogus"),
    (lambda: q.render(SC, P, samples=4096), TypeError, "samples"),              # raytrace option, analytic engine
    (lambda: q.render(SC, P, engine="magic"), ValueError, "engine"),
    (lambda: q.render(SC, [[0, 0, np.nan, 0, 0, 0]]), ValueError, "poses"),
    (lambda: q.render(SC, [[0, 0, 0]]), ValueError, "poses"),
    (lambda: q.render(SC, "not poses"), ValueError, "poses"),
    (lambda: q.render(SC, P, engine="raytrace", samples=2.5), TypeError, "samples"),
    (lambda: q.render(SC, P, engine="raytrace", bounces=True), TypeError, "bounces"),
    (lambda: q.locate(SC, P, bogus=1), TypeError, "bogus"),
    (lambda: q.locate(SC, P, algorithm=None), TypeError, "algorithm"),
    (lambda: q.locate(SC, P, inverse="linear"), ValueError, "inverse"),
    (lambda: q.estimate(SC, P, realizations=2.5), TypeError, "realizations"),
    (lambda: q.estimate(SC, P, realizations=True), TypeError, "realizations"),
    (lambda: q.estimate(SC, P, realizations=0), ValueError, "realizations"),
    (lambda: q.estimate(SC, P, realizations="3"), TypeError, "realizations"),
    (lambda: q.estimate(SC, P, algorithm=None), TypeError, "algorithm"),
    (lambda: q.estimate(SC, P, algorithm=[]), TypeError, "algorithm"),
    (lambda: q.estimate(SC, P, algorithm=["ippe", "nope"]), ValueError, "algorithm"),
    (lambda: q.estimate(SC, P, snr_db=float("nan")), ValueError, "snr_db"),
    (lambda: q.estimate(SC, P, snr_db="10"), TypeError, "snr_db"),
    (lambda: q.estimate(SC, P, seed=-1), ValueError, "seed"),
    (lambda: q.estimate(SC, P, seed=1.0), TypeError, "seed"),
    (lambda: q.estimate(SC, P, noise="loud"), ValueError, "noise"),
    (lambda: q.estimate(SC, P, ratio_rule="max"), ValueError, "ratio_rule"),
    (lambda: q.estimate(SC, P, bogus=1), TypeError, "bogus"),
    (lambda: q.summarize(None), TypeError, "est"),
    (lambda: q.summarize({"ok": []}), TypeError, "est"),
    (lambda: measure(q.render(SC, P), SC, realizations=2.5), TypeError, "realizations"),
    (lambda: run_study("quick", "/tmp/never", workers=1.5), TypeError, "workers"),
    (lambda: run_study("quick", "/tmp/never", workers=0), ValueError, "workers"),
    (lambda: run_study("quick", "/tmp/never", resume="yes"), TypeError, "resume"),
    (lambda: run_study(42, "/tmp/never"), TypeError, "study"),
    (lambda: SC.replace("receiver.aperture.side_mm", "3"), ValueError, "side_mm"),
])
def test_bad_arguments_name_themselves(call, exc, name):
    with pytest.raises(exc, match=name) as e:
        call()
    assert isinstance(e.value, q.InputError), type(e.value)
    assert "\n" not in str(e.value).strip() or isinstance(e.value, q.SceneError)


def test_numpy_integers_are_counts():
    est = q.estimate(SC, P, realizations=np.int64(3), seed=np.int32(1), snr_db=np.float64(30))
    assert est.ok.shape == (1, 3) and est.ok.all()
