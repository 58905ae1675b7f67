"""The planner's output, the ``dmdbench plan`` sub-command, and strict BenchConfig parsing."""

import json

import pytest
from dmdbench.bench.config import BenchConfig, ConfigError, list_configs, load_config, parse_config
from dmdbench.bench.effects import STAGE_ORDER, plan

from dmdbench.cli import build_parser
from dmdbench.cli import main as main_cli

NOISE_AND_DETECTOR = {"photon_scaling", "background", "shot_noise", "gain_noise",
                      "detector_bandwidth", "digitizer"}
TEMPORAL = {"temporal_integration", "clock_offset", "trigger_jitter", "transition_dark_time"}


def test_static_disk_ideal_plans_no_temporal_noise_or_detector_stage():
    p = plan("static-disk", "ideal")
    assert p.names == ("lit_rows", "inner_products")
    skipped = dict(p.skipped)
    assert set(skipped) == set(STAGE_ORDER) - set(p.names)
    assert TEMPORAL | NOISE_AND_DETECTOR <= set(skipped)
    assert "static scene" in skipped["temporal_integration"]
    assert "frame 0 only" in dict(p.stages)["inner_products"]
    assert not p.random


def test_fig5_harsh_plans_every_stage_in_order_each_with_its_reason():
    p = plan("fig5", "harsh")
    assert p.names == STAGE_ORDER and p.skipped == ()
    reasons = dict(p.stages)
    assert all(reasons[name] for name in STAGE_ORDER)
    assert "frames change" in reasons["temporal_integration"]
    assert "10000 Hz" in reasons["detector_bandwidth"] and p.random


def test_paper_plan_skips_the_identity_mapping_and_no_flux_skips_shot_noise(ideal_config):
    p = plan("fig5", "paper")
    assert not p.runs("optics_mapping") and p.runs("optics_blur") and p.runs("shot_noise")
    assert "one to one" in dict(p.skipped)["optics_mapping"]
    dark = ideal_config.with_changes(projector=dict(contrast_ratio=100.0))
    q = plan("fig5", dark)
    assert q.runs("contrast_leakage") and not q.runs("shot_noise")
    assert "no photon budget" in dict(q.skipped)["shot_noise"]
    with pytest.raises(KeyError):
        q.runs("no_such_stage")


def test_plan_takes_a_scene_object_and_defaults_to_ideal():
    from dmdbench.sequences import load_scene
    from dmdbench.sequences.sequence_file import PRESETS_DIR

    p = plan(load_scene(PRESETS_DIR / "static-disk.toml"))
    assert p.config.name == "ideal" and p.facts.static


def _run_cli(argv, capsys):
    args = build_parser().parse_args(argv)
    assert args.func(args) == 0
    return capsys.readouterr().out


def test_cli_plan_json_for_fig5_harsh(capsys):
    out = json.loads(_run_cli(["plan", "fig5", "--config", "harsh", "--json", "--seed", "3"],
                              capsys))
    assert set(out) == {"stages", "skipped"}
    assert [s["name"] for s in out["stages"]] == list(STAGE_ORDER)
    assert all(set(s) == {"name", "reason"} and s["reason"] for s in out["stages"])
    shot = next(s for s in out["stages"] if s["name"] == "shot_noise")
    assert "seed 3" in shot["reason"]


def test_cli_plan_text_defaults_to_ideal(capsys):
    out = _run_cli(["plan", "static-disk"], capsys)
    assert "bench config ideal" in out and "skipped:" in out
    runs = out.split("skipped:")[0]
    assert "shot_noise" not in runs and "temporal_integration" not in runs


def test_cli_plan_json_for_static_disk_ideal(capsys):
    out = json.loads(_run_cli(["plan", "static-disk", "--json"], capsys))
    assert [s["name"] for s in out["stages"]] == ["lit_rows", "inner_products"]
    assert all(set(s) == {"name", "why"} for s in out["skipped"])


# -- BenchConfig --------------------------------------------------------------------------------


def test_presets_load_and_paper_is_the_default():
    assert {"ideal", "paper", "harsh"} <= set(list_configs())
    assert load_config("paper") == BenchConfig()
    ideal = load_config("ideal")
    assert ideal.light.flux_pe_per_mirror_us is None and ideal.pmt.bandwidth_hz is None
    for name in ("ideal", "paper", "harsh"):
        cfg = load_config(name)
        assert parse_config(cfg.to_toml(), "round-trip") == cfg


def test_config_file_path_and_partial_file_take_paper_defaults(tmp_path):
    path = tmp_path / "bench.toml"
    path.write_text("[light]\nflux_pe_per_mirror_us = 0.02\n")
    cfg = load_config(path)
    assert cfg.light.flux_pe_per_mirror_us == 0.02 and cfg.pmt == BenchConfig().pmt
    assert cfg.source == str(path)
    with pytest.raises(FileNotFoundError, match="presets"):
        load_config(tmp_path / "missing.toml")


@pytest.mark.parametrize("text, field, hint", [
    ("[light]\nflux = 1.0\n", "light.flux", "allowed in [light]"),
    ("[lights]\n", "lights", "unknown table"),
    ("[pmt]\nbandwidth_hz = nan\n", "pmt.bandwidth_hz", "number"),
    ("[pmt]\nbandwidth_hz = -5.0\n", "pmt.bandwidth_hz", "> 0"),
    ("[pmt]\nexcess_noise_factor = 0.5\n", "pmt.excess_noise_factor", ">= 1"),
    ("[pmt]\ngain_e_per_pe = true\n", "pmt.gain_e_per_pe", "a number"),
    ("[digitizer]\nbits = 8.0\n", "digitizer.bits", "integer"),
    ("[digitizer]\nsamples_per_slot = \"none\"\n", "digitizer.samples_per_slot", "integer"),
    ("[pattern_dmd]\ntransition_ns = 4.5\n", "pattern_dmd.transition_ns", "integer"),
    ("[projector]\ncontrast_ratio = 0.5\n", "projector.contrast_ratio", ">= 1"),
    ("[light]\ncollection_efficiency = inf\n", "light.collection_efficiency", "<= 1"),
    ("[optics]\noffset_mirrors = [1.0]\n", "optics.offset_mirrors", "two numbers"),
    ("[optics]\noffset_mirrors = [1.0, nan]\n", "optics.offset_mirrors[1]", "number"),
    ("[bench]\nnmae = \"x\"\n", "bench.nmae", "name, description"),
    ("[light]\nflux_pe_per_mirror_us = \"none\"\n", "light.flux_pe_per_mirror_us",
     "photon budget"),
    ("[light\n", "file", "TOML"),
])
def test_config_errors_name_the_file_the_field_and_what_is_allowed(text, field, hint):
    with pytest.raises(ConfigError) as info:
        parse_config(text, "my-bench.toml")
    err = info.value
    assert isinstance(err, ValueError)
    assert err.file == "my-bench.toml" and err.field == field
    assert hint in err.message and str(err).startswith("my-bench.toml: ")


def test_cli_plan_text_prints_no_empty_heading(capsys):
    """fig5 under harsh runs every stage: "skipped: none", never a bare heading."""
    assert main_cli(["plan", "fig5", "--config", "harsh"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[-1] == "skipped: none, every stage runs"
    for i, line in enumerate(lines[:-1]):
        if line.endswith(":") and i > 0:  # a heading: something indented follows
            assert lines[i + 1].startswith("  "), lines
    assert main_cli(["plan", "static-disk"]) == 0
    text = capsys.readouterr().out
    assert "runs:\n  " in text and "skipped:\n  " in text


def test_format_plan_says_none_under_an_empty_heading(ideal_config):
    from dmdbench.workflows.plan import format_plan

    text = format_plan({"stages": [], "skipped": []}, "x", ideal_config)
    assert text.splitlines()[1:] == ["runs: none", "skipped: none, every stage runs"]
