"""roboeye.validation: argument types, bounded documents, range checks (property tests)."""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from roboeye.errors import UserError
from roboeye.validation.arguments import float_in, floats_in, int_in, port_url
from roboeye.validation.documents import (
    MAX_DEPTH,
    bounded_lines,
    load_document,
    parse_json,
    parse_toml,
    parse_yaml,
    read_text,
)
from roboeye.validation.numbers import check_array, check_number


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1e6, 0), st.floats(0, 1e6))
def test_float_in_accepts_exactly_the_finite_values_in_range(value: float, lo: float,
                                                             hi: float) -> None:
    parse = float_in(lo, hi)
    text = repr(value)
    if math.isfinite(value) and lo <= value <= hi:
        assert parse(text) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError, match=r"expected a number in"):
            parse(text)


@given(st.integers(-10**30, 10**30), st.integers(-100, 0), st.integers(0, 100))
def test_int_in_bounds(value: int, lo: int, hi: int) -> None:
    parse = int_in(lo, hi)
    if lo <= value <= hi:
        assert parse(str(value)) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError):
            parse(str(value))


@pytest.mark.parametrize("text", ["9" * 5000, "1.5", "nan", "", "0x10", "1e3"])
def test_int_in_refuses_what_is_not_a_small_integer(text: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        int_in(0, 10**6)(text)


def test_floats_in_needs_the_count_and_the_range() -> None:
    parse = floats_in(3, -10, 10)
    assert parse("1, 2,-3") == (1.0, 2.0, -3.0)
    for bad in ("1,2", "1,2,3,4", "1,nan,2", "1,2,11", "a,b,c"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse(bad)


@pytest.mark.parametrize("url", ["/dev/ttyACM3", "socket://localhost:5000",
                                 "rfc2217://10.0.0.2:2217", "socket://[::1]:65535"])
def test_port_urls_accepted(url: str) -> None:
    assert port_url(url) == url


@pytest.mark.parametrize("url", ["socket://h:0", "socket://h:65536", "socket://h:",
                                 "socket://:80", "loop://", "spy://x", "", "socket://h:8x"])
def test_port_urls_refused(url: str) -> None:
    with pytest.raises(argparse.ArgumentTypeError):
        port_url(url)


@pytest.mark.parametrize("text", ['{"a": NaN}', '[Infinity]', '{"x": 1e400}',
                                  '{"n": ' + "7" * 30 + "}", "[" * 50 + "]" * 50,
                                  "[" * 100_000])
def test_json_refuses_non_finite_huge_and_deep(text: str) -> None:
    with pytest.raises(UserError, match=r"^poses\.json: "):
        parse_json(text, "poses.json")


def test_json_nesting_up_to_the_limit_is_fine() -> None:
    depth = MAX_DEPTH - 1
    assert parse_json("[" * depth + "1" + "]" * depth, "x") is not None


@pytest.mark.parametrize("text", ["a: .nan", "a: [1.0e+400]", "a: &x [1]\nb: *x",
                                  "a: " + "[" * 50 + "]" * 50, "a: " + "9" * 5000,
                                  "a: [1, 2", "\t- x"])
def test_yaml_refuses_aliases_non_finite_and_malformed(text: str) -> None:
    with pytest.raises(UserError, match=r"^c\.yaml: "):
        parse_yaml(text, "c.yaml")


@pytest.mark.parametrize("text", ["x = nan", "x = -inf", "x = [inf]", "x = 9223372036854775808",
                                  "x = " + "[" * 60 + "]" * 60, "x = [1,"])
def test_toml_refuses_non_finite_huge_and_malformed(text: str) -> None:
    with pytest.raises(UserError, match=r"^p\.toml: "):
        parse_toml(text, "p.toml")


def test_files_that_are_not_regular_utf8_or_small_are_refused(tmp_path: Path) -> None:
    os.mkfifo(tmp_path / "fifo.json")
    (tmp_path / "dir.json").mkdir()
    (tmp_path / "latin1.json").write_bytes(b'{"name": "caf\xe9"}')
    (tmp_path / "big.json").write_bytes(b" " * 2000)
    cases = {"fifo.json": "not a regular file", "dir.json": "is a directory",
             "latin1.json": "not UTF-8", "missing.json": "not found",
             "big.json": "larger than 1000 bytes"}
    for name, message in cases.items():
        start = time.monotonic()
        with pytest.raises(UserError, match=message):
            read_text(tmp_path / name, "file", max_bytes=1000)
        assert time.monotonic() - start < 1.0  # a FIFO with no writer does not block
    with pytest.raises(UserError, match=r"big\.json: larger"):
        load_document(tmp_path / "big.json", "observations file", parse_json, max_bytes=1000)


def test_bounded_lines_skip_a_huge_line_without_holding_it(tmp_path: Path) -> None:
    path = tmp_path / "lines"
    path.write_text("short\n" + "x" * 5000 + "\nafter\n" + "y" * 50)
    with path.open() as handle:
        lines = list(bounded_lines(handle, max_chars=100))
    assert lines == [(1, "short\n"), (2, None), (3, "after\n"), (4, "y" * 50)]


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=8))
def test_check_array_refuses_any_non_finite_or_out_of_range(values: list[float]) -> None:
    fine = all(math.isfinite(v) and abs(v) <= 1e3 for v in values)
    if fine:
        assert check_array(values, "f", -1e3, 1e3).tolist() == values
    else:
        with pytest.raises(UserError, match=r"^f: expected finite numbers in -1000\.\.1000"):
            check_array(values, "f", -1e3, 1e3)


def test_check_number_refuses_bools_strings_and_huge_ints() -> None:
    for value in (True, "1", None, [1], 10**400):
        with pytest.raises(UserError, match=r"^k: expected"):
            check_number(value, "k", 0, 10)
