"""`roboeye tasks list --json` prints every task as the `tasks_list` request returns it."""

from __future__ import annotations

import contextlib
import io
import json
from unittest import mock

from hypothesis import given, settings
from hypothesis import strategies as st

from roboeye.cli import main
from roboeye.daemon import cli

_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=3),
    max_leaves=8)
_RECORD = st.fixed_dictionaries({
    "id": st.integers(1, 10**6),
    "kind": st.sampled_from(["pick_and_place", "sort", "stack", "move_to", "home"]),
    "state": st.sampled_from(["queued", "running", "done", "failed", "cancelled"]),
    "attempts": st.integers(0, 9),
    "result": st.none() | st.dictionaries(st.text(max_size=6), _JSON, max_size=3),
    "params": st.dictionaries(st.text(max_size=6), _JSON, max_size=4),
    "history": st.lists(st.fixed_dictionaries({"t_s": st.floats(0, 1e6),
                                               "state": st.text(max_size=8)}), max_size=4),
})


@settings(max_examples=100, deadline=None)
@given(records=st.lists(_RECORD, max_size=4))
def test_tasks_list_json_prints_the_full_records(records) -> None:
    """What each task was for (params) and its history are printed, not only its state."""
    async def tasks_list(socket, op, **fields):
        assert op == "tasks_list"
        return {"tasks": records}

    out = io.StringIO()
    with mock.patch.object(cli, "_request", tasks_list), contextlib.redirect_stdout(out):
        assert main(["tasks", "list", "--socket", "unused.sock", "--json"]) == 0
    printed = [json.loads(line) for line in out.getvalue().splitlines()]
    assert printed == records
