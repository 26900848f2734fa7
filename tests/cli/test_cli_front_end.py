"""The front-end and reproduction commands: the gain and the ADC are stated, bad values name the flag."""
import json

import pytest

from qadasim.cli import main


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


POSE = ["--pose", "0.5", "0.5", "0", "0", "0", "30"]


def test_noise_none_says_whether_quantization_is_applied(capsys):
    code, out, _ = _run(capsys, "estimate", "aparicio2021", *POSE, "--noise", "none", "--realizations", "1")
    assert code == 0 and "quantization applied" in out and "(auto, from the scene)" in out
    code, out, _ = _run(capsys, "estimate", "aparicio2021", *POSE, "--noise", "none", "--realizations", "1",
                        "--adc", "off", "--gain", "1e6")
    assert code == 0 and "ADC off" in out and "no quantization" in out and "(fixed)" in out


def test_front_end_json(capsys):
    code, out, _ = _run(capsys, "estimate", "aparicio2021", *POSE, "--realizations", "2", "--snr-reference",
                        "measured", "--json")
    fe = json.loads(out)["front_end"]
    assert code == 0 and fe["gain"] == "auto" and fe["snr_reference"] == "measured"
    assert 0 < fe["adc"]["utilisation_max"] <= 0.8 + 1e-9 and fe["adc"]["clipped_rate"] == 0
    assert fe["gain_choice"]["fill"] == 0.8


@pytest.mark.parametrize("argv, needle", [
    (["estimate", "aparicio2021", *POSE, "--gain", "loud"], "--gain"),
    (["estimate", "aparicio2021", *POSE, "--gain", "-3"], "--gain"),
    (["reproduce", "aparicio2021", "--out", "x", "--references", "sum,bogus"], "--references"),
    (["twin", "aparicio2021", "--out", "x"], "needs a room"),
    (["twin", "aparicio2021-experiment-room", "--out", "x", "--reflectance", "1.5"], "--reflectance"),
])
def test_errors_name_the_argument(capsys, argv, needle):
    code, out, err = _run(capsys, *argv)
    assert code == 2 and needle in err and out == ""
