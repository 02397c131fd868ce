"""ucmr-reproduce: which parts are up to date, and the committed tables regenerate from their JSON."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from recipes import policy_results, reproduce, tables

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"


def committed_part_results() -> list[Path]:
    """Every committed policy_results JSON (they record their protocol since the baselines landed)."""
    return sorted(p for p in RESULTS.glob("*.json") if "train_configs" in json.loads(p.read_text()))


def test_a_part_is_skipped_only_while_its_json_has_the_current_fingerprint(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)  # the configs are read from recipes/configs
    cfg = reproduce.ReproduceConfig(scale="cpu", results_dir=str(tmp_path))
    part = reproduce.PARTS["table2_gaifo"]
    path = part.out(str(tmp_path), "cpu").with_suffix(".json")
    assert not reproduce.up_to_date(cfg, part)  # nothing there yet
    current = reproduce.fingerprint(cfg, part)
    path.write_text(json.dumps({"fingerprint": current}))
    assert reproduce.up_to_date(cfg, part)
    stale = json.loads(json.dumps(current))
    stale["train_configs"]["gaifo_self_bc"]["gaifo"]["lr"] *= 2  # a run made with another discriminator lr
    path.write_text(json.dumps({"fingerprint": stale}))
    assert not reproduce.up_to_date(cfg, part)
    # each variant's config is the method's: GAIfO runs record the discriminator, not ACGD's curriculum
    assert "curriculum" not in current["train_configs"]["gaifo_self_bc"]
    assert current["train_configs"]["gaifo_no_self_bc"]["self_bc"]["enabled"] is False


def test_a_part_committed_before_a_config_field_existed_is_still_up_to_date(tmp_path, monkeypatch):
    """A field added later with the value the part ran under does not make it stale; another value does."""
    monkeypatch.chdir(REPO)
    cfg = reproduce.ReproduceConfig(scale="cpu", results_dir=str(tmp_path))
    part = reproduce.PARTS["table2_ours"]
    old = json.loads(json.dumps(reproduce.fingerprint(cfg, part)))
    del old["data_config"]["scene"]  # as recorded before scene variation
    for config in old["train_configs"].values():
        del config["method"], config["ppo"]["anneal_lr"]
    path = part.out(str(tmp_path), "cpu").with_suffix(".json")
    path.write_text(json.dumps({"fingerprint": old}))
    assert reproduce.up_to_date(cfg, part)
    old["data_config"]["seed"] += 1
    path.write_text(json.dumps({"fingerprint": old}))
    assert not reproduce.up_to_date(cfg, part)


def test_the_generic_encoder_parts_fingerprint_the_generic_encoder_config(monkeypatch):
    monkeypatch.chdir(REPO)
    cfg = reproduce.ReproduceConfig(scale="cpu")
    ucmr = reproduce.fingerprint(cfg, reproduce.PARTS["table2_ours"])
    generic = reproduce.fingerprint(cfg, reproduce.PARTS["table2_generic_ours"])
    assert ucmr["encoder_config"]["mixup"]["mode"] == "blend" and generic["encoder_config"]["mixup"]["mode"] == "none"
    assert generic["encoder_config"]["crom"]["epochs"] == 0  # no audio labels


def test_the_ec2_part_is_up_to_date_while_its_json_has_the_current_config(tmp_path, monkeypatch):
    import dataclasses

    monkeypatch.chdir(REPO)
    cfg = reproduce.ReproduceConfig(scale="cpu", only=["ec2"], results_dir=str(tmp_path), dry_run=True)
    assert reproduce.run(cfg) == {"ec2": "to run"}
    config = dataclasses.asdict(reproduce.ec2_config(cfg))
    (tmp_path / "ec2_cpu.json").write_text(json.dumps({"config": config | {"progress": False}}))
    assert reproduce.run(cfg) == {"ec2": "up to date"}
    (tmp_path / "ec2_cpu.json").write_text(json.dumps({"config": config | {"bc_steps": 1}}))
    assert reproduce.run(cfg) == {"ec2": "to run"}


def test_unknown_parts_and_scales_are_named_in_one_error():
    with pytest.raises(ValueError, match=r"scale must be one of.*; unknown part\(s\) \['table9'\]"):
        reproduce.ReproduceConfig(scale="gpu", only=["table9"])


@pytest.mark.parametrize("path", committed_part_results(), ids=lambda p: p.stem)
def test_a_committed_result_table_is_its_json_rendered(path):
    assert policy_results.markdown(json.loads(path.read_text())) == path.with_suffix(".md").read_text()


@pytest.mark.parametrize("path", committed_part_results(), ids=lambda p: p.stem)
def test_a_committed_part_matches_the_current_configs(path, monkeypatch):
    """Fails when a config changes without its committed result being regenerated."""
    monkeypatch.chdir(REPO)
    data = json.loads(path.read_text())
    if "fingerprint" not in data:
        pytest.skip(f"{path.name} is not an ucmr-reproduce part")
    part = next(p for p in reproduce.PARTS.values() if p.out("results", "cpu").name == path.stem)
    assert reproduce.up_to_date(reproduce.ReproduceConfig(scale="cpu"), part)


@pytest.mark.parametrize("name", sorted(tables.TABLES))
def test_a_committed_table_is_rebuilt_from_the_part_json(name, monkeypatch):
    monkeypatch.chdir(REPO)
    table = tables.table_path(str(RESULTS), name, "cpu")
    assert table.exists(), f"{table} is not committed: run ucmr-reproduce --scale cpu"
    assert tables.TABLES[name]("results", "cpu") == table.read_text()


def test_the_committed_scene_probe_table_is_its_json_rendered():
    from recipes import scene_probe

    path = RESULTS / "scene_probe_cpu_water.json"
    assert scene_probe.markdown(json.loads(path.read_text())) == path.with_suffix(".md").read_text()


def test_a_part_records_the_inputs_it_built_and_not_those_an_earlier_part_built(tmp_path, monkeypatch):
    monkeypatch.chdir(REPO)
    cfg = reproduce.ReproduceConfig(scale="cpu", results_dir=str(tmp_path), work_dir=str(tmp_path / "work"))
    inputs = reproduce.Inputs(cfg)
    built = []

    def dataset(task):
        if task not in built:
            built.append(task)
            inputs.timings[f"collect_{task}_s"] = 1.0
        return str(tmp_path / task)

    def encoder(name, task):
        if (name, task) not in built:
            built.append((name, task))
            inputs.timings[f"encoder_{name}_{task}_s"] = 2.0
        return str(tmp_path / "encoder")

    monkeypatch.setattr(inputs, "dataset", dataset)
    monkeypatch.setattr(inputs, "encoder", encoder)
    monkeypatch.setattr(reproduce, "dataset_labeler", lambda root: {"version": 1})
    monkeypatch.setattr(policy_results, "collect", lambda rc: {"runs": []})
    written = {}
    monkeypatch.setattr(policy_results, "write", lambda rc, results, argv, command, extra: written.update(extra))
    reproduce.run_part(cfg, reproduce.PARTS["table2_gaifo"], inputs)
    assert written["inputs_built_s"] == {"encoder_ucmr_water_s": 2.0, "collect_water_s": 1.0}
    reproduce.run_part(cfg, reproduce.PARTS["table2_acgd"], inputs)  # the same dataset and encoder, built before
    assert written["inputs_built_s"] == {}
    reproduce.run_part(cfg, reproduce.PARTS["table2_generic_gaifo"], inputs)
    assert written["inputs_built_s"] == {"encoder_generic_water_s": 2.0}


def test_table4_shows_the_ordering_and_the_wall_time_from_the_part_json(tmp_path):
    def runs(best):
        return [{"best_val_success": b, "test": {"success_rate": b}, "train_s": 600.0} for b in best]

    part = reproduce.PARTS["table4_sand"]
    path = part.out(str(tmp_path), "cpu").with_suffix(".json")
    data = {"command": "ucmr-reproduce --scale=cpu '--only=[table4_sand]'", "wall_s_this_call": 1800.0,
            "inputs_built_s": {"collect_sand_s": 120.0, "encoder_ucmr_sand_s": 900.0},
            "runs": {"self_bc": runs([0.2, 0.4]), "acgd_no_self_bc": runs([0.6, 0.8])}}  # fmt: skip
    path.write_text(json.dumps(data))
    table = tables.table4_markdown(str(tmp_path), "cpu")
    assert "| ours with Self-BC | 30.0 ± 10.0 | 30.0 ± 10.0 | 81.19 |" in table
    assert "- ours with Self-BC above ACGD without Self-BC: paper 81.19 vs 45.54; here 30.0 ± 10.0 vs 70.0" in table
    assert "**reversed**" in table and "not measured on this task" in table
    assert (
        "- table4_sand: 40 min of runs (median run 10 min); the call that wrote it 30 min, after building "
        "collect_sand (2 min), encoder_ucmr_sand (15 min)"
    ) in table


def test_fig9_explains_a_failed_ordering_from_each_target_s_reward_landscape_and_names_the_targets_without_one(
    tmp_path,
):
    def part(name, best):
        runs = [{"best_val_success": b, "test": {"success_rate": b}, "train_s": 600.0} for b in best]
        path = reproduce.PARTS[name].out(str(tmp_path), "cpu").with_suffix(".json")
        path.write_text(json.dumps({"command": f"ucmr-reproduce --only=[{name}]", "wall_s_this_call": 600.0,
                                    "runs": {"self_bc": runs, "image_reward_self_bc": runs}}))  # fmt: skip

    part("fig9_quantitative_50", [0.0, 0.0])
    table = tables.fig9_markdown(str(tmp_path), "cpu")
    assert "**tied**" in table and "not measured on this task" in table

    landscape = {"trained_policies": [{"run": "q50", "successes": "0/16", "mean_reward": 3.0,
                                       "best_success_reward": 5.0}], "task": "quantitative", "target_ml": 100.0,
                 "searched": [{"success": True}, {"success": True}, {"success": False}],
                 "variants": {"multimodal": {"auc": 0.9, "successes_among_top_10": 7}}}  # fmt: skip
    (tmp_path / "reward_landscape_cpu_quantitative_50.json").write_text(json.dumps(landscape))
    table = tables.fig9_markdown(str(tmp_path), "cpu")
    assert "of quantitative to 100 ml (with the beam search's 2 successes, from its own starts) (`" in table
    assert "`q50` 0/16 (3.00)" in table and "the search falls short" in table
    assert "not measured on this task" not in table and "has not been measured" not in table

    part("fig9_quantitative_10", [0.2, 0.4])
    table = tables.fig9_markdown(str(tmp_path), "cpu")
    assert "*10 %:* the search has not been measured at this target." in table

    def solvability(found):  # a beam search at one target: successes from `found` of its starts
        searches = [{"success": {"actions": [0]} if hit else None,
                     "most_in_cup_within_spill_tolerance": {"in_target_ml": 18.0}} for hit in found]  # fmt: skip
        return json.dumps({"width": 48, "tasks": {"quantitative": {"target_ml": 20.0, "searches": searches}}})

    (tmp_path / "solvability_cpu.json").write_text(solvability([False, False]))  # the default target's: not 10 %'s
    assert "*The task.*" not in tables.fig9_markdown(str(tmp_path), "cpu")
    (tmp_path / "solvability_cpu_quantitative_10.json").write_text(solvability([True, False]))
    table = tables.fig9_markdown(str(tmp_path), "cpu")
    assert "(`results/solvability_cpu_quantitative_10.json`), find a successful quantitative pour to 20 ml from only " \
           "1 of the 2 episode starts" in table  # fmt: skip
    assert "*10 %:* the search has not been measured at this target." in table
    assert "below chance" not in table

    landscape_10 = {**landscape, "target_ml": 20.0, "searched": [],
                    "trained_policies": [{"run": "q10", "successes": "0/16", "mean_reward": 6.0,
                                          "best_success_reward": 4.0}],
                    "variants": {"multimodal": {"auc": 0.41, "successes_among_top_10": 0}}}  # fmt: skip
    (tmp_path / "reward_landscape_cpu_quantitative_10.json").write_text(json.dumps(landscape_10))
    table = tables.fig9_markdown(str(tmp_path), "cpu")
    assert "of quantitative to 20 ml (`" in table and "AUC 0.41 (below chance: it pays failures more)" in table
    assert "`q10` 0/16 (6.00)" in table and "the reward pays what they do" in table
    assert table.count("*The reward.* On the reward landscape's") == table.count("*The search.* On the") == 1
    assert "has not been measured" not in table


def test_the_encoder_fingerprint_follows_the_saved_tensors_not_their_order(tmp_path):
    import torch
    from safetensors.torch import save_file

    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b, c):
        d.mkdir()
    w, bias = torch.arange(6.0).reshape(2, 3), torch.ones(2)
    save_file({"w": w, "b": bias}, a / "model.safetensors")
    save_file({"b": bias, "w": w}, b / "model.safetensors")
    save_file({"w": w, "b": bias + 1e-6}, c / "model.safetensors")
    from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint

    assert saved_weights_fingerprint(a) == saved_weights_fingerprint(b)
    assert saved_weights_fingerprint(a) != saved_weights_fingerprint(c)
    assert saved_weights_fingerprint(tmp_path / "none") is None


def test_a_table_says_which_parts_ran_on_a_rebuilt_encoder():
    """Two parts on one unfingerprinted build say nothing; a part on a fingerprinted rebuild at the same
    path is named beside the others, per encoder."""
    old = {"encoder_path": "outputs/reproduce/cpu/encoder_generic/encoder", "encoder_fingerprint": None}
    ucmr = {"encoder_path": "outputs/encoder_cpu_v2/encoder"}
    parts = {"table2_ours": ucmr, "table2_acgd": ucmr, "table2_generic_ours": old}
    assert tables.encoder_builds_section(parts) == []
    rebuilt = {**old, "encoder_fingerprint": "0123456789abcdef"}
    lines = tables.encoder_builds_section({**parts, "table2_generic_gaifo": rebuilt})
    text = "\n".join(lines)
    assert "weights 0123456789ab`" not in text and "weights 0123456789ab): table2_generic_gaifo" in text
    assert "weights not fingerprinted): table2_generic_ours" in text
    assert "table2_ours" not in text  # the UCMR parts share one build


def test_acgd_reads_its_success_threshold_from_a_report_on_the_encoder_it_runs_on(tmp_path):
    """A cosine threshold chosen on UCMR's features is not one on the generic encoder's (nor on sand's
    encoder, nor on a rebuild): those ACGD parts take the threshold of their own landscape report; the
    committed UCMR water ACGD part keeps the policy config's."""
    results = str(tmp_path)
    generic = reproduce.PARTS["table2_generic_acgd"]
    with pytest.raises(FileNotFoundError, match="reward_landscape_cpu_water_generic.json"):
        generic.train_flags(results, "cpu")
    generic.out(results, "cpu").with_suffix(".json").write_text(json.dumps({"fingerprint": {}}))
    assert not reproduce.up_to_date(reproduce.ReproduceConfig(results_dir=results), generic)  # no report: to run
    report = generic.landscape_report(results, "cpu")
    report.write_text(json.dumps({"own_success_signal": {"threshold": 0.417}}))
    assert "--curriculum.success_image_sim=0.417" in generic.train_flags(results, "cpu")
    assert not any("success_image_sim" in f for f in reproduce.PARTS["table2_acgd"].train_flags(results, "cpu"))
    for name, landscape in (("table2_cnn_acgd", "water_ucmr"), ("table4_sand", "sand")):
        assert (
            reproduce.PARTS[name].landscape_report(results, "paper").name == f"reward_landscape_paper_{landscape}.json"
        )


def test_a_part_s_landscape_is_written_when_missing_or_made_on_another_build_of_its_encoder(tmp_path, monkeypatch):
    import torch
    from safetensors.torch import save_file

    from recipes import reward_landscape

    encoder = tmp_path / "encoder"
    encoder.mkdir()
    save_file({"w": torch.ones(3)}, encoder / "model.safetensors")
    written = []

    def fake_run(cfg, argv):
        written.append(cfg)
        Path(cfg.out).with_suffix(".json").write_text(json.dumps({"encoder_fingerprint": "stands for a build"}))

    monkeypatch.setattr(reward_landscape, "run", fake_run)

    class Inputs:
        timings = {}

        def encoder(self, name, task):
            return str(encoder)

        def dataset(self, task):
            return str(tmp_path / "sand_data")

    cfg, part = reproduce.ReproduceConfig(results_dir=str(tmp_path)), reproduce.PARTS["table4_sand"]
    reproduce.ensure_landscape(cfg, part, Inputs())  # missing
    assert len(written) == 1 and written[0].encoder_path == str(encoder)
    assert written[0].train_overrides == ["--env.task=sand"] and written[0].dataset_root == str(tmp_path / "sand_data")
    assert Path(written[0].out).with_suffix(".json") == part.landscape_report(str(tmp_path), "cpu")
    assert "landscape_sand_s" in Inputs.timings
    reproduce.ensure_landscape(cfg, part, Inputs())  # made on "another build"
    assert len(written) == 2
    from ucmr_policy.encoders.checkpoint import saved_weights_fingerprint

    report = part.landscape_report(str(tmp_path), "cpu")
    report.write_text(json.dumps({"encoder_fingerprint": saved_weights_fingerprint(encoder)}))
    reproduce.ensure_landscape(cfg, part, Inputs())  # on this build: kept
    assert len(written) == 2
    reproduce.ensure_landscape(cfg, reproduce.PARTS["table2_acgd"], Inputs())  # none: the config's threshold
    assert len(written) == 2


def test_each_acgd_part_s_threshold_is_listed_with_how_well_its_report_says_it_separates(tmp_path):
    curriculum = {"curriculum": {"success_image_sim": 0.279}}
    generic = {"train_configs": {"acgd_self_bc": curriculum, "acgd_no_self_bc": curriculum}}
    parts = {"table2_generic_acgd": generic, "table2_ours": {"train_configs": {"self_bc": {}}}}
    signal = {"threshold": 0.279, "balanced_accuracy": 0.567, "true_positive_rate": 0.96, "true_negative_rate": 0.17}
    report = reproduce.PARTS["table2_generic_acgd"].landscape_report(str(tmp_path), "cpu")
    report.write_text(json.dumps({"own_success_signal": signal}))
    text = "\n".join(tables.acgd_thresholds_section(parts, str(tmp_path), "cpu"))
    assert "- table2_generic_acgd: 0.279 (balanced accuracy 57 %; it calls 96 % of the successful and 83 % of" in text
    assert "table2_ours" not in text  # no ACGD variant
    report.write_text(json.dumps({"own_success_signal": {**signal, "threshold": 0.5}}))  # another threshold's report
    lines = tables.acgd_thresholds_section(parts, str(tmp_path), "cpu")
    assert lines[-1] == "- table2_generic_acgd: 0.279"
    assert tables.acgd_thresholds_section({"table2_ours": parts["table2_ours"]}, str(tmp_path), "cpu") == []


def test_a_part_shows_the_paper_s_values_of_its_own_row_beside_its_results():
    """The paper's ResNet50 row is 0 % throughout and it has no simple-CNN row: a part on those encoders
    must not show the UCMR row's values as its paper's."""
    cfg = reproduce.ReproduceConfig()  # the committed results: the generic ACGD part's threshold report
    paper = {n: reproduce.results_config(cfg, reproduce.PARTS[n], "-", "-").paper_best
             for n in ("table2_acgd", "table2_generic_acgd", "table2_cnn_ours")}  # fmt: skip
    assert paper["table2_acgd"]["acgd_self_bc"] == 66.32
    assert paper["table2_generic_acgd"]["acgd_self_bc"] == 0.0 and paper["table2_cnn_ours"] == {}
