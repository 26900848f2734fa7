"""Helpers of the robustness tests (imported by name: the test folders are not packages): scenes and
studies as TOML text, and the CLI run in process."""
import json
import math
import tomllib

from qadasim.cli import main
from qadasim.config import REPO_ROOT


def toml_value(v) -> str:
    """A Python value as TOML (inline tables and arrays; nan and inf as TOML writes them)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items() if x is not None) + "}"
    raise TypeError(type(v))


def _key(k) -> str:
    k = str(k)
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def to_toml(d: dict) -> str:
    return "".join(f"{_key(k)} = {toml_value(v)}\n" for k, v in d.items() if v is not None)


def bundled_scene(name: str = "aparicio2021") -> dict:
    return tomllib.loads((REPO_ROOT / "scenes" / f"{name}.toml").read_text())


def set_key(d: dict, key: str, value) -> dict:
    """``d`` with the dotted key (``leds[0].code``) set; intermediate tables are created."""
    node = d
    parts = key.split(".")
    for p in parts[:-1]:
        name, _, idx = p.partition("[")
        node = node.setdefault(name, {})
        if idx:
            node = node[int(idx[:-1])]
    name, _, idx = parts[-1].partition("[")
    if idx:
        node[name][int(idx[:-1])] = value
    else:
        node[name] = value
    return d


def run_cli(capsys, *argv):
    """(exit code, stdout, stderr) of ``qadasim argv`` run in this process."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(res, cmd: str, *needles: str):
    """``res`` = (code, stdout, stderr): exit code 2 and exactly one line ``qadasim <cmd>: error: …``
    on stderr holding every needle."""
    code, _, err = res
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert len(lines) == 1 and lines[0].startswith(f"qadasim {cmd}: error: "), err
    for n in needles:
        assert n in lines[0], (n, lines[0])
