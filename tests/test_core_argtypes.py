"""core/argtypes.py: the command-line value types every entry point shares refuse with the rule,
through a real argparse parser (exit 2, the flag and the rule on stderr)."""

from __future__ import annotations

import argparse

import pytest

from uvms.core.argtypes import int_at_least, positive_seconds


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="t")
    p.add_argument("--count", type=int_at_least(1))
    p.add_argument("--load", type=int_at_least(0))
    p.add_argument("--seconds", type=positive_seconds)
    return p


def test_whole_numbers_at_least_a_bound_are_taken():
    a = _parser().parse_args(["--count", "3", "--load", "0", "--seconds", "0.5"])
    assert (a.count, a.load, a.seconds) == (3, 0, 0.5)


@pytest.mark.parametrize("argv, says", [
    (["--count", "0"], "argument --count: must be >= 1, got '0'"),
    (["--load", "-1"], "argument --load: must be >= 0, got '-1'"),
    (["--load", "2.5"], "argument --load: expected a whole number, got '2.5'"),
    (["--seconds", "inf"], "argument --seconds: must be a finite number > 0, got 'inf'"),
])
def test_a_bad_value_is_refused_naming_the_flag_and_the_rule(argv, says, capsys):
    with pytest.raises(SystemExit) as e:
        _parser().parse_args(argv)
    assert e.value.code == 2
    assert says in capsys.readouterr().err
