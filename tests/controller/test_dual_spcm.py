"""The spcm:// driver's second analog channel (``?off=ch1``): a second PMT, on DMD 2's
off-state path, on channel 1 of a 16-bit card whose markers ride in channel 0's top bits
(docs/hardware.md; issue 27, step 1), on the fake of Spectrum's package.

What it expects: the spcm fake card's second channel.
"""

from __future__ import annotations

import numpy as np
import pytest
from dmdbench.contracts.ports import MARK_FIRST, MARK_SLOT
from dmdbench.controller.drivers.spcm import open_spcm, parse_spcm_url

from tests.fakes_spcm import FakeCard

FRAME, SLOT, FRAMES, RATE_HZ = 100, 25, 6, 1_000_000  # samples; 1 µs a sample
RUN = FRAME * FRAMES


def _on(i):
    return np.where(i >= 0, 10 + i % 7, 0)


def _off(i):
    return np.where(i >= 0, 20 + i % 5, 0)


class TwoPMTs:
    """Channel 0: the on PMT's codes, X0 (every frame), X1 (every slot), X2 (every other
    slot: a program of two steps); channel 1: the off PMT's codes, through the fake card's
    channel-1 hook (where the ladder would be)."""

    def __init__(self, clip_at=None):
        self.clip_at, self._off = clip_at, None

    def __call__(self, first, n, rate_hz):
        i = first + np.arange(n)
        inside = (i >= 0) & (i < RUN)
        x0 = inside & (i % FRAME < 5)
        x1 = inside & (i % SLOT < 3)
        x2 = x1 & ((i // SLOT) % 2 == 0)
        self._off = _off(i).astype(np.int16)
        if self.clip_at is not None:
            self._off[i == self.clip_at] = 8191
        return _on(i), (x0 | x1 << 1 | x2 << 2).astype(np.uint8)

    def channel_1(self, xbits):
        return self._off


def _detector(fake_spcm, monkeypatch, query="off=ch1", clip_at=None):
    source = TwoPMTs(clip_at)
    card = FakeCard(source=source)
    module = fake_spcm({"/dev/spcm0": card})
    monkeypatch.setattr(module.Card, "_ladder", source.channel_1)
    det = open_spcm("detector", f"spcm:///dev/spcm0?rate_hz={RATE_HZ}&{query}", module=module)
    return det, card


def _all(det):
    det.configure(gain=1.0, sample_period_ns=0)
    det.arm()
    blocks = []
    while not blocks or not blocks[-1].last:
        blocks.append(det.fetch(7))
    return blocks


def test_a_second_pmt_on_channel_1_is_summed_per_slot_like_channel_0(fake_spcm, monkeypatch):
    det, card = _detector(fake_spcm, monkeypatch)
    try:
        assert det.channels() == 2
        blocks = _all(det)
        assert card.channels == 0x3 and card.amp1_mv == card.amp_mv == 500
        values = np.concatenate([b.values for b in blocks])
        off = np.concatenate([b.values_off for b in blocks])
        markers = np.concatenate([b.markers for b in blocks])
        starts = np.arange(0, RUN, SLOT)
        want_on = [_on(np.arange(s, s + SLOT)).sum() for s in starts]
        want_off = [_off(np.arange(s, s + SLOT)).sum() for s in starts]
        assert values.tolist() == want_on and off.tolist() == want_off
        assert np.all(markers & MARK_SLOT)
        assert (markers[0::2] & MARK_FIRST).all() and not (markers[1::2] & MARK_FIRST).any()
        assert not np.concatenate([b.saturated for b in blocks]).any()
    finally:
        det.close()


def test_channel_1_clipping_saturates_its_slot_and_sampled_mode_keeps_both(fake_spcm, monkeypatch):
    det, _ = _detector(fake_spcm, monkeypatch, clip_at=3 * SLOT + 4)
    try:
        saturated = np.concatenate([b.saturated for b in _all(det)])
        assert np.flatnonzero(saturated).tolist() == [3]
    finally:
        det.close()
    det, _ = _detector(fake_spcm, monkeypatch, "off=ch1&off_range_mv=1000")
    try:
        det.configure(gain=1.0, sample_period_ns=1000)
        det.arm()
        blocks = []
        while not blocks or not blocks[-1].last:
            blocks.append(det.fetch(64))
        t = np.concatenate([b.t_ns for b in blocks]) // 1000
        assert np.concatenate([b.values_off for b in blocks]).tolist() == _off(t).tolist()
        assert np.concatenate([b.values for b in blocks]).tolist() == _on(t).tolist()
    finally:
        det.close()


def test_one_channel_by_default_and_channel_1_cannot_be_both():
    assert parse_spcm_url("spcm:///dev/spcm0")["off"] == "none"
    with pytest.raises(ValueError, match="both want channel 1"):
        parse_spcm_url("spcm:///dev/spcm0?off=ch1&markers=ch1")
    with pytest.raises(ValueError, match="off=none|ch1"):
        parse_spcm_url("spcm:///dev/spcm0?off=ch2")


def test_without_off_the_card_records_one_channel(fake_spcm, monkeypatch):
    det, card = _detector(fake_spcm, monkeypatch, "range_mv=500")
    try:
        assert det.channels() == 1
        blocks = _all(det)
        assert card.channels == 0x1 and all(b.values_off is None for b in blocks)
    finally:
        det.close()
