"""Inputs that escaped as tracebacks (issue 23, item 2) are one-line errors naming the argument, or
(the hooded receiver in a room) run: a black hood only removes light, so a hooded validate runs
like the bare one."""
import pytest

from qadasim.errors import InputError
from qadasim.report.study import summarize

from robustkit import REPO_ROOT, assert_one_line_error, bundled_scene, set_key, to_toml


@pytest.mark.slow
def test_hooded_receiver_in_a_room_validates(cli, tmp_path):
    d = set_key(bundled_scene("aparicio2021-room"), "receiver.hood.height_mm", 3)
    p = tmp_path / "hooded.toml"
    p.write_text(to_toml(d))
    code, _, err = cli("validate", p, "--no-raytrace", "--quick", "--out", tmp_path / "D")
    assert code == 0 and "Traceback" not in err, err
    assert (tmp_path / "D" / "summary.md").is_file()


@pytest.mark.parametrize("address, needle", [("tls://127.0.0.1:1", "TLS"), ("wss://127.0.0.1:1", "TLS"),
                                             ("foo://127.0.0.1:1", "unknown protocol")])
def test_scheduler_address_is_checked_before_work(cli, tmp_path, address, needle):
    """Without a TLS client configuration a tls:// connection cannot be tried (Dask raised a
    TypeError); the address is refused before the output folder exists."""
    out = tmp_path / "o"
    study = REPO_ROOT / "scenes" / "studies" / "quick.toml"
    assert_one_line_error(cli("study", study, "--scheduler", address, "--out", out), "study", "--scheduler", needle)
    assert not out.exists()


def test_negative_seed(cli):
    assert_one_line_error(cli("calibrate", "aparicio2021", "--simulate", 5, "--seed", -1), "calibrate", "--seed")


@pytest.mark.parametrize("arg, needle", [(None, "NoneType"), ([1, 2], "list"), ({}, "'algorithm'")])
def test_study_summarize_argument(arg, needle):
    with pytest.raises(InputError) as e:
        summarize(arg)
    msg = str(e.value)
    assert msg.startswith("cols: ") and needle in msg and "\n" not in msg, msg


def test_top_level_summarize_argument():
    import qadasim as q

    with pytest.raises(InputError) as e:
        q.summarize(None)
    assert str(e.value).startswith("est: ") and "\n" not in str(e.value)


def test_twin_with_too_few_leds_for_pnp(cli, tmp_path):
    """Three LEDs ran every case of the twin and ended in a TypeError formatting a mean of no poses;
    refused before any work, naming the scene and the solver's need."""
    d = bundled_scene("aparicio2021-room")
    d["leds"] = d["leds"][:3]
    p = tmp_path / "three.toml"
    p.write_text(to_toml(d))
    assert_one_line_error(cli("twin", p, "--out", tmp_path / "o", "--quick"), "twin", "scene", "ippe needs ≥ 4 LEDs",
                          "has 3")
    assert not (tmp_path / "o").exists()
