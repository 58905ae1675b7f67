import numpy as np
import pytest
from dmdbench.bench.pattern_dmd import PatternDMDModel, export_patterns
from dmdbench.contracts import geometry as geo
from dmdbench.contracts.patterns import moment_patterns
from dmdbench.contracts.patterns.moments import floyd_steinberg, grid_patterns, upsample
from scipy import ndimage


@pytest.fixture(scope="module")
def ps():
    return moment_patterns()


def test_upsampled_ramps_are_exactly_linear_in_moment_coordinates():
    x, y = geo.moment_axes()
    g = grid_patterns()
    np.testing.assert_allclose(upsample(g[1]), np.broadcast_to(x[geo.FIELD[1]] / 256, (768, 768)),
                               atol=1e-12)
    np.testing.assert_allclose(upsample(g[2]), np.broadcast_to(y[:, None] / 256, (768, 768)),
                               atol=1e-12)


def test_plain_zoom_bends_the_edges_which_is_why_we_pad():
    g = grid_patterns()[1]
    plain = ndimage.zoom(g, 3, order=3, grid_mode=True, mode="nearest")
    assert np.abs(plain - upsample(g)).max() > 1e-4


def test_grey_weights_are_three_times_the_moment_coordinates(ps):
    x3, y3 = geo.moment_axes_thirds()
    field = geo.FIELD
    assert (ps.grey_weights[0][field] == 1).all()
    np.testing.assert_array_equal(ps.grey_weights[1][field], np.broadcast_to(x3[field[1]],
                                                                              (768, 768)))
    np.testing.assert_array_equal(ps.grey_weights[2][field], np.broadcast_to(y3[:, None],
                                                                              (768, 768)))
    outside = np.ones((768, 1024), bool)
    outside[field] = False
    assert not ps.grey_weights[:, outside].any() and not ps.binary[:, outside].any()


def test_dithered_patterns_are_binary_and_s1_is_all_on(ps):
    assert ps.binary.dtype == np.uint8 and set(np.unique(ps.binary)) <= {0, 1}
    assert ps.binary[0][geo.FIELD].all()


def test_dithering_preserves_local_mean(ps):
    # the mean over any 24x24 block of the dithered S2 is within 1/50 of the grey one
    grey = ps.grey[1][geo.FIELD].reshape(32, 24, 32, 24).mean(axis=(1, 3))
    bits = ps.binary[1][geo.FIELD].reshape(32, 24, 32, 24).mean(axis=(1, 3))
    assert np.abs(grey - bits).max() < 0.02


def test_floyd_steinberg_of_constant_half_is_a_checkerboard_like_half():
    out = floyd_steinberg(np.full((64, 64), 0.5))
    assert out.mean() == pytest.approx(0.5, abs=0.01)


def test_centroid_of_the_patterns_themselves(ps):
    # <S2, S1>/<S1, S1> over the whole field = mean x = (N + 1)/2 with grey; close with dithering
    g = ps.grey_weights[:, geo.FIELD[0], geo.FIELD[1]].astype(np.int64)
    b = ps.binary[:, geo.FIELD[0], geo.FIELD[1]].astype(np.int64)
    grey_x = g[1].sum() * ps.grey_scale[1] / g[0].sum()
    dith_x = b[1].sum() * ps.binary_scale[1] / b[0].sum()
    assert grey_x == pytest.approx(128.5, abs=1e-12)
    assert dith_x == pytest.approx(128.5, abs=0.1)


def test_schedule_repeats_s1_s2_s3_on_whole_triples(ps):
    dmd = PatternDMDModel(ps.binary, pattern_period_ns=45_000, phase_ns=10_000)
    sched = dmd.schedule(0, 1_000_000)
    assert sched[0].tolist() == [10_000, 55_000, 0]
    assert sched[:, 2].tolist() == [0, 1, 2] * (len(sched) // 3)
    assert (np.diff(sched[:, 0]) == 45_000).all() and sched[-1, 1] <= 1_000_000
    # a phase that puts tick 0 before t0 starts on the next whole S1
    sched = PatternDMDModel(ps.binary, phase_ns=-50_000).schedule(0, 1_000_000)
    assert sched[0, 2] == 0 and sched[0, 0] == -50_000 + 3 * 45_000
    assert dmd.frame_rate_hz == pytest.approx(7407.407, rel=1e-6)


def test_a_display_program_holds_each_plane_for_its_units_of_ticks(ps):
    """Bit-plane style: plane 0 for 3 ticks, plane 2 for 1, plane 1 for 2: U = 6 ticks a pass,
    steps back to back, passes on whole multiples of U from the first whole one."""
    dmd = PatternDMDModel(ps.binary, pattern_period_ns=1_000, phase_ns=-2_500)
    dmd.program = ((0, 3), (2, 1), (1, 2))
    sched = dmd.schedule(0, 40_000)
    u = 6
    first_tick = -(-2_500 // 1_000)  # ceil(2 500 / 1 000): the first tick starting at t >= 0
    first_pass = -(-first_tick // u) * u  # the first of those that starts a pass
    assert sched[0, 0] == -2_500 + first_pass * 1_000
    assert sched[:, 2].tolist() == [0, 2, 1] * (len(sched) // 3)
    lengths = (sched[:, 1] - sched[:, 0]).tolist()
    assert lengths == [3_000, 1_000, 2_000] * (len(sched) // 3)
    assert np.array_equal(sched[1:, 0], sched[:-1, 1])  # back to back
    assert sched[-1, 1] <= 40_000 and sched[-1, 1] + u * 1_000 > 40_000
    assert dmd.frame_rate_hz == pytest.approx(1e9 / 6_000)


def test_export_writes_png_npy_and_alp_bytes(ps, tmp_path):
    paths = export_patterns(ps, tmp_path)
    assert [p.name for p in paths] == ["S1.png", "S2.png", "S3.png", "patterns.npy",
                                       "patterns.alp.bin"]
    np.testing.assert_array_equal(np.load(tmp_path / "patterns.npy"), ps.binary)
    raw = np.frombuffer((tmp_path / "patterns.alp.bin").read_bytes(), np.uint8)
    np.testing.assert_array_equal(geo.unpack_binary(raw.reshape(3, 768, 128)), ps.binary)
    with pytest.raises(FileExistsError, match="--force"):
        export_patterns(ps, tmp_path)
