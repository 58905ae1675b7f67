"""Segmentation of the detector stream into slots (controller/firmware/segment.py), field by
field, against slots written out by hand from the markers."""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT
from dmdbench.controller.firmware.segment import SLOT_FIELDS, segment_per_slot, segment_sampled

S, F = MARK_SLOT, MARK_SLOT | MARK_FIRST
PERIOD = 10  # ns between samples


def samples(markers, values=None, saturated=None, t0=1000):
    markers = np.asarray(markers, np.uint8)
    n = len(markers)
    return {"values": np.arange(1.0, n + 1) if values is None else np.asarray(values, float),
            "markers": markers, "t_ns": t0 + PERIOD * np.arange(n, dtype=np.int64),
            "saturated": np.zeros(n, bool) if saturated is None else np.asarray(saturated)}


def check_fields(slots):
    assert set(slots) == set(SLOT_FIELDS)
    for name, dtype in SLOT_FIELDS.items():
        assert slots[name].dtype == np.dtype(dtype), name
    assert len({len(v) for v in slots.values()}) == 1


def test_per_slot_every_sample_is_a_slot_broken_without_its_marker():
    s = samples([F, S, 0, S], saturated=[False, True, False, False])
    slots, used = segment_per_slot(s)
    check_fields(slots)
    assert used == 4
    assert slots["t_ns"].tolist() == [1000, 1010, 1020, 1030]
    assert slots["value"].tolist() == [1, 2, 3, 4]
    assert slots["ok"].tolist() == [True, True, False, True]
    assert slots["first"].tolist() == [True, False, False, False]
    assert slots["saturated"].tolist() == [False, True, False, False]
    assert slots["end_ns"].tolist() == [-1] * 4  # the integrator reports starts only


@pytest.mark.parametrize("final", [False, True])
def test_sampled_slots_run_from_marker_to_marker(final):
    # samples:  0  1  2  3  4  5  6  7  8
    markers = [0, F, 0, 0, S, 0, S, 0, 0]
    sat = [True, False, False, False, False, True, False, False, False]
    slots, used = segment_sampled(samples(markers, saturated=sat), PERIOD, final=final)
    check_fields(slots)
    starts = [1, 4, 6] if final else [1, 4]
    assert slots["t_ns"].tolist() == [1000 + PERIOD * k for k in starts]
    sums = {1: 2 + 3 + 4, 4: 5 + 6, 6: 7 + 8 + 9}  # values are index + 1
    assert slots["value"].tolist() == [sums[k] for k in starts]
    assert slots["saturated"].tolist() == [False, True, False][: len(starts)]  # sample 0: none
    assert slots["first"].tolist() == [True, False, False][: len(starts)]
    assert slots["ok"].all()
    ends = [1040, 1060, 1080 + PERIOD] if final else [1040, 1060]  # last: after its last sample
    assert slots["end_ns"].tolist() == ends
    assert used == (9 if final else 6)  # not final: slot 6.. stays open


def test_a_marker_on_the_last_sample_ends_the_slot_before_it_there():
    slots, used = segment_sampled(samples([S, 0, 0, S]), PERIOD, final=True)
    assert slots["t_ns"].tolist() == [1000, 1030]
    assert slots["end_ns"].tolist() == [1030, 1030 + PERIOD]
    assert slots["value"].tolist() == [6, 4] and used == 4


@pytest.mark.parametrize("final, used", [(False, 0), (True, 5)])
def test_samples_without_a_marker_wait_or_are_dropped_at_the_end(final, used):
    slots, n = segment_sampled(samples([0] * 5), PERIOD, final=final)
    check_fields(slots)
    assert len(slots["t_ns"]) == 0 and n == used


def test_one_open_slot_is_kept_and_what_came_before_it_dropped():
    slots, used = segment_sampled(samples([0, 0, S, 0]), PERIOD, final=False)
    assert len(slots["t_ns"]) == 0 and used == 2
