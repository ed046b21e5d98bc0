"""A task's messages name the object it selects in words ("marker 4: look", "red block: not
seen"), never as a Python dict or with a None in it."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from roboeye.daemon.runner import selection_name

selections = st.fixed_dictionaries({}, optional={
    "marker_id": st.one_of(st.none(), st.integers(0, 999)),
    "colour": st.one_of(st.none(), st.sampled_from(["red", "blue", "light-green"])),
    "block_class": st.one_of(st.none(), st.sampled_from(["small", "large", "cube-30"]))})


@given(selections)
def test_a_selection_is_named_in_words(select: dict) -> None:
    name = selection_name(select)
    assert not any(mark in name for mark in ("{", "}", "'", "None", ":"))
    if select.get("marker_id") is not None:
        assert name == f"marker {select['marker_id']}"
    else:
        assert name.endswith("block") or name == "any object"
        assert all(str(v) in name for k, v in select.items() if v is not None)
