"""A probes file that is empty, truncated, damaged or foreign is a ProbeError naming the file and what
is wrong — through the API (load_probes, the hybrid engine's ``probes`` option) and the command line
(``probes info FILE``, ``--probes FILE``): one line, exit code 2, never a traceback (issue 23.1).

The probes are made here, without the ray tracer: a ProbeSet of the right identity and shape (the
smallest settings of tests/engines/test_probes.py) with made-up coefficients."""
import json
import zipfile

import numpy as np
import pytest

import qadasim as q
from qadasim.config import HybridOptions
from qadasim.engines.probes import ProbeError, ProbeSet, get_probes, load_probes, plane_path, probe_grid, probe_identity

from robustkit import assert_one_line_error

#: the smallest probes of tests/engines/test_probes.py
TINY = dict(probe_step_m=0.5, directions=32, degree=8, replicas=2)
FLAGS = ["--probe-step-m", 0.5, "--directions", 32, "--degree", 8, "--replicas", 2]


def _probes(sc=None) -> ProbeSet:
    sc = sc or q.load_scene("aparicio2021-room")
    o = HybridOptions(**TINY)
    xs, ys = probe_grid(sc, o)
    S = (o.degree + 1) ** 2
    c = np.random.default_rng(0).uniform(0, 1e-3, (2, 1, len(ys), len(xs), len(sc.leds), S)).astype(np.float32)
    return ProbeSet(xs=xs, ys=ys, zs=np.array([0.0]), degree=o.degree, coeffs=c, led_ids=sc.led_ids,
                    identity=probe_identity(sc, o), meta=META | {"scene": sc.name})


#: the build statistics as qadasim.engines.raytrace.probes writes them (per replica, per LED)
META = {"time_s": 1.45, "rays": 10195392, "points": 81, "directions": 2048, "cache_orders": [8, 9],
        "truncation_error": [[5e-4, 5.2e-4, 5.4e-4, 5.9e-4], [3.3e-4, 3.1e-4, 3.2e-4, 2.8e-4]],
        "order_ratio": [[0.747, 0.747, 0.747, 0.747], [0.747, 0.747, 0.747, 0.747]]}


@pytest.fixture(scope="module")
def good(tmp_path_factory):
    return _probes().save(tmp_path_factory.mktemp("probes") / "good.npz")


def _arrays(good) -> dict:
    with np.load(good) as z:
        return {k: z[k] for k in z.files}


def _flip(raw: bytes, i: int) -> bytes:
    b = bytearray(raw)
    b[i] ^= 0xFF
    return bytes(b)


def _bad_files(good, d):
    """name → (file, words its error must hold)."""
    raw = good.read_bytes()
    out = {}

    def put(name, data, *needles):
        p = d / f"{name}.npz"
        if callable(data):
            data(p)
        else:
            p.write_bytes(data)
        out[name] = (p, needles)

    put("empty", b"", "empty")
    put("half", raw[: len(raw) // 2], "truncated or damaged")
    put("flipped", _flip(raw, len(raw) // 2), "truncated or damaged")
    put("text", b"x,y\n1,2\n", "not an .npz")
    put("npy", lambda p: p.write_bytes(_npy_bytes()), "not an .npz")
    put("foreign-npz", lambda p: np.savez(p, a=np.zeros(3)), "missing array", "coeffs")
    put("foreign-zip", lambda p: zipfile.ZipFile(p, "w").writestr("readme.txt", "hello"), "missing array")
    a = _arrays(good)
    put("no-coeffs", lambda p: np.savez(p, **{k: v for k, v in a.items() if k != "coeffs"}), "missing array", "coeffs")
    put("coeffs-5d", lambda p: np.savez(p, **a | {"coeffs": a["coeffs"][0]}), "coeffs has shape")
    put("coeffs-too-few-leds", lambda p: np.savez(p, **a | {"coeffs": a["coeffs"][..., :2, :]}), "coeffs has shape")
    put("coeffs-int", lambda p: np.savez(p, **a | {"coeffs": a["coeffs"].astype(np.int32)}), "not floating")
    put("coeffs-nan", lambda p: np.savez(p, **a | {"coeffs": a["coeffs"] * np.nan}), "NaN")
    put("xs-2d", lambda p: np.savez(p, **a | {"xs": a["xs"][None]}), "xs", "1-D")
    put("xs-unsorted", lambda p: np.savez(p, **a | {"xs": a["xs"][::-1]}), "xs", "increasing")
    info = json.loads(str(a["info"]))
    put("info-not-json", lambda p: np.savez(p, **a | {"info": np.array("{degree")}), "info", "JSON")
    put("info-list", lambda p: np.savez(p, **a | {"info": np.array("[1, 2]")}), "info", "not an object")
    put("info-number-array", lambda p: np.savez(p, **a | {"info": np.zeros(3)}), "info", "not a JSON string")
    put("info-no-identity", lambda p: np.savez(p, **a | {"info": np.array(json.dumps(
        {k: v for k, v in info.items() if k != "identity"}))}), "info", "identity")
    put("identity-no-key", lambda p: np.savez(p, **a | {"info": np.array(json.dumps(
        info | {"identity": {"room": 1}}))}), "identity", "key")
    put("degree-text", lambda p: np.savez(p, **a | {"info": np.array(json.dumps(info | {"degree": "8"}))}), "degree")
    put("meta-text", lambda p: np.savez(p, **a | {"info": np.array(json.dumps(info | {"meta": "x"}))}), "meta")
    return out


def _npy_bytes() -> bytes:
    import io

    f = io.BytesIO()
    np.save(f, np.zeros(4))
    return f.getvalue()


@pytest.fixture(scope="module")
def bad(good, tmp_path_factory):
    return _bad_files(good, tmp_path_factory.mktemp("bad"))


BAD = ["empty", "half", "flipped", "text", "npy", "foreign-npz", "foreign-zip", "no-coeffs", "coeffs-5d",
       "coeffs-too-few-leds", "coeffs-int", "coeffs-nan", "xs-2d", "xs-unsorted", "info-not-json", "info-list",
       "info-number-array", "info-no-identity", "identity-no-key", "degree-text", "meta-text"]


def test_a_good_file_reads_back(good, cli):
    ps = load_probes(good)
    assert ps.coeffs.shape[0] == 2 and ps.coeffs.dtype == np.float32 and ps.key
    code, out, _ = cli("probes", "info", good, "--json")
    assert code == 0 and json.loads(out)["replicas"] == 2


@pytest.mark.parametrize("name", BAD)
def test_a_bad_file_is_one_probe_error_naming_it(bad, name):
    path, needles = bad[name]
    with pytest.raises(ProbeError) as e:
        load_probes(path)
    msg = str(e.value)
    assert msg.startswith(f"probes: {path} is not a probes file: ") and "\n" not in msg, msg
    for n in needles:
        assert n in msg, (n, msg)


@pytest.mark.parametrize("name", ["empty", "half", "flipped", "text", "foreign-npz", "no-coeffs", "coeffs-5d",
                                  "identity-no-key"])
def test_probes_info_on_a_bad_file_is_one_line(bad, cli, name):
    path, needles = bad[name]
    assert_one_line_error(cli("probes", "info", path), "probes", str(path), *needles)


@pytest.mark.parametrize("name", ["half", "flipped", "foreign-npz", "coeffs-5d"])
def test_render_with_a_bad_probes_file_is_one_line(bad, cli, name):
    path, needles = bad[name]
    assert_one_line_error(cli("render", "aparicio2021-room", "--pose", 0.3, 0.2, 0, 0, 0, 30, "--engine", "hybrid",
                              "--probes", path, *FLAGS), "render", str(path), *needles)


def test_every_flipped_byte_and_every_truncation_is_a_probe_error(good, tmp_path):
    """No byte of the file, damaged, lets another exception out (a stored zip header field may be
    damaged harmlessly: the file then reads as it was)."""
    raw = good.read_bytes()
    f = tmp_path / "f.npz"
    ref = load_probes(good)
    cases = [_flip(raw, i) for i in range(0, len(raw), max(1, len(raw) // 300))]
    cases += [_flip(raw, i) for i in range(max(0, len(raw) - 200), len(raw))]      # the zip's central directory
    cases += [raw[:n] for n in range(0, len(raw), max(1, len(raw) // 60))]
    for data in cases:
        f.write_bytes(data)
        try:
            ps = load_probes(f)
        except ProbeError as e:
            assert str(e).startswith(f"probes: {f} is not a probes file: ") and "\n" not in str(e)
        else:
            assert np.array_equal(ps.coeffs, ref.coeffs) and ps.identity == ref.identity


def test_a_damaged_cache_file_is_built_again(monkeypatch, tmp_path):
    """A plane in the probe cache that cannot be read is rebuilt (here: the builder stands in), not an error."""
    monkeypatch.setenv("QADASIM_PROBES_DIR", str(tmp_path))
    sc = q.load_scene("aparicio2021-room")
    o = HybridOptions(**TINY)
    path = plane_path(sc, probe_identity(sc, o), 0.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"PK\x03\x04 damaged")
    built = []

    def fake_build(scene, opts, heights, identity=None):
        built.append(heights)
        return _probes(scene)

    monkeypatch.setattr("qadasim.engines.probes.build", fake_build)
    ps = get_probes(sc, o, log=lambda m: None)
    assert built == [[0.0]] and load_probes(path).key == ps.key
