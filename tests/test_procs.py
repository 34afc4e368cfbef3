"""fallin.tools.processes.supervisor: fewer_gc_pauses raises the collector's threshold while a loop runs, and restores
it, even on error."""

from __future__ import annotations

import gc

import pytest

from fallin.tools.processes.supervisor import GC_THRESHOLD, fewer_gc_pauses


def test_the_threshold_is_raised_inside_and_restored_after_even_on_error() -> None:
    before = gc.get_threshold()
    with fewer_gc_pauses():
        assert gc.get_threshold() == (GC_THRESHOLD, *before[1:])
    assert gc.get_threshold() == before
    with pytest.raises(RuntimeError), fewer_gc_pauses():
        raise RuntimeError("a loop that fails")
    assert gc.get_threshold() == before
