"""Negative numbers in exponent form are values, not options (issue 23, CLI numbers): argparse's
own pattern only knows -3 and -0.5, so ``--pose 0.3 0.2 -1e-3 …`` and ``--snr-db -1e6`` were
refused with "expected … argument(s)"."""
import argparse
import re

import pytest

from qadasim.cli import COMMANDS, build_parser

from robustkit import assert_one_line_error


def test_locate_reads_a_pose_in_exponent_form(cli):
    code, out, err = cli("locate", "aparicio2021", "--pose", "0.3", "0.2", "-1e-3", "0", "0", "0", "-q")
    assert code == 0, err
    truth = next(l for l in out.splitlines() if l.startswith("truth"))
    assert "z=-0.0010" in truth


@pytest.mark.parametrize("value, want", [("-1e-3", -1e-3), ("-1E6", -1e6), ("-.5e+1", -5.0), ("-2.", -2.0)])
def test_the_parsed_value_is_the_number(value, want):
    argv = ["estimate", "aparicio2021", "--pose", "0", "0", value, "0", "0", "0", "--snr-db", value]
    args = build_parser(argv).parse_args(argv)
    assert args.pose == [[0.0, 0.0, want, 0.0, 0.0, 0.0]]
    assert args.snr_db == want


def test_minus_inf_reaches_the_flag_check(cli):
    # not "expected one argument": the flag's own check names it and says why
    assert_one_line_error(cli("estimate", "aparicio2021", "--pose", "0", "0", "0", "0", "0", "0", "--snr-db", "-inf"),
                          "estimate", "--snr-db", "not a finite number")


def _subparsers(p: argparse.ArgumentParser):
    yield p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for sp in dict.fromkeys(a.choices.values()):
                yield from _subparsers(sp)


def _numeric_flags(p: argparse.ArgumentParser):
    """(flag, nargs) of the options that take numbers (their type accepts '1')."""
    for a in p._actions:
        if not a.option_strings or a.nargs == 0 or a.type is None or a.choices is not None:
            continue
        try:
            a.type("1")
        except Exception:
            continue
        yield a.option_strings[-1], a.nargs


def test_every_numeric_flag_of_every_command_takes_minus_1e_minus_3(capsys):
    seen = 0
    for cmd in COMMANDS:
        for p in _subparsers(build_parser([cmd])):
            for flag, nargs in _numeric_flags(p):
                n = nargs if isinstance(nargs, int) else 1
                try:
                    p.parse_known_args([flag] + ["-1e-3"] * n)
                except SystemExit:
                    pass
                err = capsys.readouterr().err
                assert not re.search(r"expected (one|at least one|\d+) argument", err), (cmd, flag, err)
                seen += 1
    assert seen > 20      # the test looked at the commands' numeric flags
