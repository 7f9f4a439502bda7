"""shieldgame.scripts.options: argparse types turn bad text into a clear argparse error."""

from __future__ import annotations

import argparse

import pytest

from shieldgame.scripts import options


@pytest.mark.parametrize(
    ("kind", "good", "bad"),
    [
        (options.positive_int, {"1": 1, "250": 250}, ["0", "-3", "1.5", "x", ""]),
        (options.non_negative_int, {"0": 0, "7": 7}, ["-1", "nan", "two"]),
        (options.seed, {"0": 0, "123456789": 123456789}, ["-1", "0x"]),
        (options.probability, {"0": 0.0, "0.1": 0.1, "1": 1.0}, ["1.01", "-0.1", "nan", "inf", "p"]),
        (options.positive_float, {"0.5": 0.5, "3": 3.0}, ["0", "-2", "inf", "nan"]),
    ],
)
def test_types_accept_good_text_and_reject_bad(kind, good: dict, bad: list[str]) -> None:
    for text, value in good.items():
        assert kind(text) == value
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError, match="expected"):
            kind(text)


def test_argparse_reports_the_option(capsys) -> None:
    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("--seeds", type=options.positive_int)
    with pytest.raises(SystemExit) as exc:
        parser.parse_args(["--seeds", "0"])
    assert exc.value.code == 2
    assert "argument --seeds: expected a positive integer, got 0" in capsys.readouterr().err
