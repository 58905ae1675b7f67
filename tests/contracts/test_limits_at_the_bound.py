"""The bounds of contracts/limits.py that tests/contracts/test_bounds_at_the_bound.py listed as
still untested at the bound (issue 30, item 3), each at limit − 1, limit and limit + 1 through
the product function that enforces it: the bit-plane depth, the display program's steps and
units, a period and a phase, an instrument's uploaded sequence, a scene's frames and its random
walk's steps, a run's samples, a sprite image's size, the trigger jitter and a fetch's samples.
Nothing at the bound is allocated: each check comes before the work it bounds.

What it expects: at the limit and one below, accepted; one above, refused with the message of
that bound (the field it names, the limit).
"""

from __future__ import annotations

import os

import pytest
from dmdbench.bench.config import ConfigError, check_run_timing, load_config
from dmdbench.bench.instruments.acquisition import check_run_size
from dmdbench.bench.scene_projector.projector import FrameStore
from dmdbench.contracts.limits import (
    DMD_ROWS,
    MAX_BITS,
    MAX_FETCH_SAMPLES,
    MAX_INPUT_BYTES,
    MAX_JITTER_SLOT_FRACTION,
    MAX_PERIOD_NS,
    MAX_PHASE_NS,
    MAX_PROGRAM_STEPS,
    MAX_PROGRAM_UNITS,
    MAX_RUN_SAMPLES,
    MAX_SCENE_FRAMES,
    MAX_SEQUENCE_BYTES,
    MAX_TRAJECTORY_STEPS,
    PACKINGS,
)
from dmdbench.contracts.patterns.bitplanes import parse_encoding
from dmdbench.contracts.ports import (
    Detector,
    HardwareError,
    Identity,
    check_program,
    check_timing,
)
from dmdbench.contracts.units import us_to_ns
from dmdbench.sequences import scene as scene_module
from dmdbench.sequences.scene import SceneError, parse_scene

AROUND = (-1, 0, 1)  # limit − 1, limit, limit + 1


def accepted(call) -> bool:
    """True when ``call()`` returns; False when it raises a ValueError (LimitError, SceneError,
    ConfigError) or a HardwareError."""
    try:
        call()
    except (ValueError, HardwareError):
        return False
    return True


@pytest.mark.parametrize("offset", AROUND)
@pytest.mark.parametrize("kind", ["bitplanes", "bitplanes-equal"])
def test_the_bit_plane_depth_at_its_bound(kind, offset):
    bits = MAX_BITS + offset
    assert accepted(lambda: parse_encoding(f"{kind}:{bits}")) is (offset <= 0)


@pytest.mark.parametrize("offset", AROUND)
def test_the_display_programs_steps_at_their_bound(offset):
    program = [(0, 1)] * (MAX_PROGRAM_STEPS + offset)
    assert accepted(lambda: check_program(program)) is (offset <= 0)


@pytest.mark.parametrize("offset", AROUND)
def test_a_program_steps_units_at_their_bound(offset):
    units = MAX_PROGRAM_UNITS + offset
    assert accepted(lambda: check_program([(0, 1), (1, units)])) is (offset <= 0)
    assert accepted(lambda: check_program([(0, 1 + offset)])) is (offset >= 0)  # and at 1


@pytest.mark.parametrize("offset", AROUND)
def test_a_period_at_its_bound_in_ns_and_in_us(offset):
    period = MAX_PERIOD_NS + offset
    assert accepted(lambda: check_timing("pattern_period_ns", period, 0)) is (offset <= 0)
    assert accepted(lambda: us_to_ns(period / 1000, "pattern time")) is (offset <= 0)


@pytest.mark.parametrize("sign", [1, -1])
@pytest.mark.parametrize("offset", AROUND)
def test_a_phase_at_its_bound_either_side_of_zero(offset, sign):
    phase = sign * (MAX_PHASE_NS + offset)
    assert accepted(lambda: check_timing("pattern_period_ns", 45_000, phase)) is (offset <= 0)


@pytest.mark.parametrize("offset", AROUND)
@pytest.mark.parametrize("packing", list(PACKINGS))
def test_an_uploaded_sequence_at_its_byte_bound(packing, offset):
    """SEQ:FRAME's frame k makes the sequence k + 1 frames long: the last frame that fits in
    MAX_SEQUENCE_BYTES is accepted, the next refused (a one-row box: nothing large is held)."""
    frame_bytes = DMD_ROWS * PACKINGS[packing]
    last = MAX_SEQUENCE_BYTES // frame_bytes - 1  # the highest frame index that fits
    store = FrameStore()
    k = last + 1 + offset if offset > 0 else last + offset
    ok = accepted(lambda: store.put(k, 0, 0, 1, 8, packing, bytes(8 if packing == "uint8"
                                                                    else 1)))
    assert ok is (offset <= 0)


def scene_text(frames: int, period_us: float = 45, walk_step_us: float | None = None) -> str:
    trajectory = ('kind = "static"\nposition_px = [128.5, 128.5]' if walk_step_us is None else
                  'kind = "random_walk"\nstart_px = [128.5, 128.5]\nstep_px_rms = 0.1\n'
                  f'seed = 1\nstep_us = {walk_step_us!r}')
    return (f"[sequence]\nframes = {frames}\nframe_period_us = {period_us!r}\n\n"
            '[[objects]]\nshape = "disk"\nradius_px = 5\n\n'
            f"[objects.trajectory]\n{trajectory}\n")


@pytest.mark.parametrize("offset", AROUND)
def test_a_scenes_frames_at_their_bound(offset):
    text = scene_text(MAX_SCENE_FRAMES + offset)
    if offset <= 0:
        assert parse_scene(text).frames == MAX_SCENE_FRAMES + offset
    else:
        with pytest.raises(SceneError, match="sequence.frames"):
            parse_scene(text)


WALK_STEPS_F = 2 * (MAX_TRAJECTORY_STEPS - 1) // 3  # 1.5·F + 1 = MAX_TRAJECTORY_STEPS


@pytest.mark.parametrize("offset,frames,period_us,step_us", [
    (-1, WALK_STEPS_F - 1, 3, 2.0),  # ceil(1.5·F − 1.5) + 1 = MAX − 1
    (0, WALK_STEPS_F, 3, 2.0),  # 1.5·F + 1 = MAX exactly
    (1, (MAX_TRAJECTORY_STEPS) // 2, 2, 1.0),  # 2·F + 1 = MAX + 1
])
def test_a_random_walks_steps_at_their_bound(offset, frames, period_us, step_us):
    """ceil(duration / step_us) + 1 steps, checked before any is drawn."""
    steps = -(-(frames * period_us) // int(step_us)) + 1
    assert steps - MAX_TRAJECTORY_STEPS == offset and frames <= MAX_SCENE_FRAMES
    text = scene_text(frames, period_us=period_us, walk_step_us=step_us)
    if offset <= 0:
        parse_scene(text)
    else:
        with pytest.raises(SceneError, match="step_us"):
            parse_scene(text)


@pytest.mark.parametrize("offset", AROUND)
@pytest.mark.parametrize("sampled", [False, True])
def test_a_runs_samples_at_their_bound(offset, sampled):
    """One sample per frame (every period 45 µs): MAX_RUN_SAMPLES frames fit, one more not;
    in sampled mode (a sample period) the same, named as samples."""
    frames = MAX_RUN_SAMPLES + offset

    def run():
        check_run_size(frames, 45_000, 45_000, 45_000 if sampled else 0)

    assert accepted(run) is (offset <= 0)
    if offset > 0:
        with pytest.raises(HardwareError, match="samples" if sampled else "slots"):
            run()


@pytest.mark.parametrize("offset", AROUND)
def test_a_sprite_images_size_at_its_bound(tmp_path, offset):
    """A sparse file of the size (nothing written): over the limit it is refused by its size
    before it is read; at the limit it gets past the size check (and then fails as an image)."""
    path = tmp_path / "sprite.npy"
    with open(path, "wb") as f:
        f.truncate(MAX_INPUT_BYTES + offset)
    assert os.path.getsize(path) == MAX_INPUT_BYTES + offset
    with pytest.raises(ValueError) as refused:
        scene_module._load_sprite_image(path)
    assert ("more than the limit" in str(refused.value)) is (offset > 0)


@pytest.mark.parametrize("offset_ns", [-1.0, 0.0, 1.0])
def test_the_trigger_jitter_at_its_bound(tmp_path, offset_ns):
    """check_run_timing at a 45 µs pattern: a jitter of MAX_JITTER_SLOT_FRACTION of the slot's
    light time (slot − transition) passes; 1 ns more is refused, naming the field."""
    path = tmp_path / "bench.toml"
    path.write_text("[clocks]\ntrigger_jitter_ns_rms = 0.0\n")
    transition = load_config(path).pattern_dmd.transition_ns  # the file's defaults' transition
    limit = MAX_JITTER_SLOT_FRACTION * (45_000 - transition)
    path.write_text(f"[clocks]\ntrigger_jitter_ns_rms = {limit + offset_ns!r}\n")
    cfg = load_config(path)
    assert cfg.pattern_dmd.transition_ns == transition > 0
    if offset_ns <= 0:
        check_run_timing(cfg, 45_000)
    else:
        with pytest.raises(ConfigError, match="clocks.trigger_jitter_ns_rms"):
            check_run_timing(cfg, 45_000)


class CountingDetector(Detector):
    """A detector port that records what ``fetch`` asked its hook for."""

    def __init__(self):
        self.asked: list[int] = []

    def _identify_hw(self):
        return Identity("test", "counting detector", "0", "0")

    def _reset_hw(self):
        pass

    def _status_hw(self):
        return "idle"

    def _stop_hw(self):
        pass

    def _configure_hw(self, gain, sample_period_ns):
        pass

    def _configuration_hw(self):
        return {"gain": 1.0, "sample_period_ns": 0}

    def _arm_hw(self):
        pass

    def _fetch_hw(self, max_samples):
        self.asked.append(max_samples)
        return None


@pytest.mark.parametrize("offset", AROUND)
def test_a_fetch_hands_out_at_most_its_bound(offset):
    """fetch(n) asks the driver for min(n, MAX_FETCH_SAMPLES): every implementation's blocks
    end at the same samples."""
    detector = CountingDetector()
    detector.fetch(MAX_FETCH_SAMPLES + offset)
    assert detector.asked == [min(MAX_FETCH_SAMPLES + offset, MAX_FETCH_SAMPLES)]
