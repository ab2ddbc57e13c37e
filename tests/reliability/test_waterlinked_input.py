"""Damaged Water Linked JSON lines: a report or WaterLinkedFormatError, nothing else."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from tests.reliability.fuzz_helpers import broken, short_fuzz

from seaspline.errors import WaterLinkedFormatError
from seaspline.io.waterlinked import parse_report
from seaspline.reliability.seeds import waterlinked_lines

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=12,
)


def _seed_objects(tmp_path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in waterlinked_lines(tmp_path).read_text().splitlines()]


def test_a_ragged_covariance_or_an_infinite_status_is_a_format_error(tmp_path: Path) -> None:
    velocity, position, _ = _seed_objects(tmp_path)
    velocity["covariance"] = [[1, 2], [3]]
    with pytest.raises(WaterLinkedFormatError, match="'covariance' must be 3 x 3 numbers"):
        parse_report(json.dumps(velocity))
    velocity["covariance"] = [["x", 0, 0], [0, 0, 0], [0, 0, 0]]
    with pytest.raises(WaterLinkedFormatError, match="'covariance'"):
        parse_report(json.dumps(velocity))
    position["status"] = float("inf")
    with pytest.raises(WaterLinkedFormatError, match="'status' is not an integer: inf"):
        parse_report(json.dumps(position))


@settings(max_examples=150, deadline=None, derandomize=True)
@given(which=st.integers(0, 2), key=st.text(max_size=12), value=json_values, data=st.data())
def test_any_field_set_to_any_json_value_gives_a_report_or_a_format_error(
    tmp_path_factory: pytest.TempPathFactory, which: int, key: str, value: object, data: st.DataObject
) -> None:
    obj = _seed_objects(tmp_path_factory.mktemp("wl"))[which]
    key = data.draw(st.sampled_from([*obj, key]))
    obj[key] = value
    # (a transducer field too, unless the draw above replaced the transducers themselves: then
    # the test's own indexing, or a list holding itself, would fail before the parser runs)
    if which == 0 and key != "transducers" and data.draw(st.booleans()):
        obj["transducers"][data.draw(st.integers(0, 3))][
            data.draw(st.sampled_from(["id", "distance", "beam_valid"]))
        ] = value
    with contextlib.suppress(WaterLinkedFormatError):
        parse_report(json.dumps(obj))


def test_damaged_lines_follow_the_outcome_rule(tmp_path: Path) -> None:
    t = short_fuzz(tmp_path, "waterlinked", 150)
    assert t.cases == 150
    assert t.failures == 0, broken(t)
