"""benchmarks/inner_products.py checks what it times: its JSON report, and exit status 1 naming
the case when a result is wrong (timings are never asserted).

What it expects: the benchmark's report keys and ratios, exit 1 naming a wrong case, each numpy
variant against written-out int64 sums
"""

from __future__ import annotations

import importlib.util
import json

import numpy as np
import pytest

from tests.paths import REPO_ROOT

SCRIPT = REPO_ROOT / "benchmarks" / "inner_products.py"
TINY = ["--frames", "9", "--grey-frames", "5", "--naive-frames", "2", "--repeat", "2", "--json"]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("inner_products_benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_report_has_the_strong_baseline_and_the_copy(bench, monkeypatch, capsys):
    monkeypatch.setattr(bench, "PAUSE_S", 0.0)
    assert bench.main(TINY) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["hard_cases_exact"] is True
    for case, variants in (("binary", {"bitwise_count", "bitwise_count_chunked",
                                       "bitwise_count_u32", "bitwise_count_threads"}),
                           ("uint8", {"masked_sum", "masked_sum_threads"})):
        r = report[case]
        assert r["exact_match"] is True and set(r["numpy_variants_us_per_frame"]) == variants
        assert r["numpy_best"] in variants
        assert r["numpy_best_us_per_frame"] == min(r["numpy_variants_us_per_frame"].values())
        assert r["speedup_vs_numpy_best"] == pytest.approx(
            r["numpy_best_us_per_frame"] / r["opencl_us_per_frame"])
        assert r["fraction_of_copy"] == pytest.approx(
            r["copy_us_per_frame"] / r["opencl_us_per_frame"])
        assert r["numpy_frames"] == 2 and r["speedup_vs_numpy"] > 0


@pytest.mark.parametrize("wrong", ["alp_binary_topdown", "uint8"])
def test_a_wrong_result_exits_1_naming_the_case(bench, monkeypatch, capsys, wrong):
    monkeypatch.setattr(bench, "PAUSE_S", 0.0)
    real = bench.InnerProducts.__call__

    def off_by_one(self, frames, packing, rows=None):
        g = real(self, frames, packing, rows=rows)
        return g + 1 if packing == wrong and len(frames) > 3 else g

    monkeypatch.setattr(bench.InnerProducts, "__call__", off_by_one)
    assert bench.main(TINY) == 1
    captured = capsys.readouterr()
    case = "binary" if wrong == "alp_binary_topdown" else "uint8"
    assert f"FAILED: {case}:" in captured.err
    assert json.loads(captured.out)[case]["exact_match"] is False


def test_the_numpy_variants_equal_a_python_sum(bench):
    """Each strong numpy variant against sums written out here (unpacked bits, int64)."""
    rng = np.random.default_rng(5)
    patterns = rng.integers(0, 2, (3, 4, 128), dtype=np.uint8)
    bits = rng.integers(0, 256, (5, 4, 16), dtype=np.uint8)
    grey = rng.integers(0, 256, (5, 4, 128), dtype=np.uint8)
    unpacked = np.unpackbits(bits, axis=-1).astype(np.int64)
    with bench.ThreadPoolExecutor(2) as pool:
        for frames, values, packing in ((bits, unpacked, "alp_binary_topdown"),
                                        (grey, grey.astype(np.int64), "uint8")):
            expected = np.einsum("krc,prc->kp", values, patterns.astype(np.int64))
            for name, fn in bench.variants(packing, frames, patterns, pool).items():
                np.testing.assert_array_equal(fn(), expected, err_msg=name)
