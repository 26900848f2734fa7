"""Issue 23.9: a saturated ratio that the ADC's quantization pulls inside ±1 must not become an image
point. Truth: the analytic render's own ratios (exactly ±1 where the spot no longer straddles)."""
import numpy as np

from qadasim import pipeline
from qadasim.config import load_scene
from qadasim.engines import render


def test_quantized_saturated_ratios_are_refused_and_only_they():
    sc = load_scene("aparicio2021")
    rng = np.random.default_rng(3)
    n = 60
    P = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n), np.radians(rng.uniform(-10, 10, (n, 2))),
              rng.uniform(0, 2 * np.pi, n)]
    tx, ty = render(sc, P).ratios()
    saturated = (np.abs(tx) >= 1 - 1e-12) | (np.abs(ty) >= 1 - 1e-12)
    assert saturated.sum() >= 10                                     # the case occurs
    e = pipeline.estimate(sc, P, realizations=1, noise="none").only()
    flagged = np.array([[f"{led} saturated ratio" in r for led in sc.led_ids] for r in e.reason[:, 0]])
    np.testing.assert_array_equal(flagged, saturated)


def test_the_issue_pose_is_not_reported_ok():
    # before: ratios 0.99999676 and 0.99995879 for two saturated LEDs, a pose 2.7 m off, 'ok'
    sc = load_scene("aparicio2021")
    P = np.array([[0.9, 0.9, 0.0, 0.0, np.radians(12.0), 0.0]])
    for inverse in ("exact", "eq3"):
        e = pipeline.estimate(sc, P, realizations=2, noise="none", inverse=inverse).only()
        assert not e.ok.any() and "L2 saturated ratio" in e.reason[0, 0] and "too few points" in e.reason[0, 0]
