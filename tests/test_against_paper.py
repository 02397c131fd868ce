"""The comparison of our Tables II and III with the paper's ordering (`recipes/against_paper.py`)."""

from __future__ import annotations

import json

from recipes import against_paper


def runs(*best: float, final: float = 0.5, diagnostics: dict | None = None, history=None) -> list[dict]:
    return [{"best_val_success": b, "test": {"success_rate": final}, "last_iteration": diagnostics or {},
             "history": history or [{"success_rate": 0.0}, {"success_rate": b}]} for b in best]  # fmt: skip


def ucmr(**variants) -> dict:
    return {"ucmr": variants}


def test_a_comparison_is_reversed_tied_or_within_the_spread_from_the_runs_means_and_stds():
    reversed_far = against_paper._compare("x", "a", "b", runs(0.1, 0.1), runs(0.9, 0.9), 80, 20)
    assert not reversed_far.holds and "**reversed**" in reversed_far.line() and "spread" not in reversed_far.line()
    close = against_paper._compare("x", "a", "b", runs(0.4, 0.6), runs(0.5, 0.55), 80, 20)  # 50±10 vs 52.5±2.5
    assert not close.holds and "**reversed** (within the spread over seeds)" in close.line()
    assert "**tied**" in against_paper._compare("x", "a", "b", runs(0.0), runs(0.0), 80, 20).line()
    assert against_paper._compare("x", "a", "b", runs(0.9), runs(0.1), 80, 20).holds
    assert against_paper._compare("x", "a", "b", runs(0.9), None, 80, 20) is None  # a part not run: no line


def test_only_the_comparisons_that_fail_get_a_reason_and_each_reads_its_measurement(tmp_path):
    gaifo = {"disc_expert_acc": 1.0, "disc_agent_acc": 0.98, "reward_mean": 0.0012}
    table = ucmr(self_bc=runs(0.9, 0.8), no_self_bc=runs(0.5, 0.4), acgd_self_bc=runs(0.7, 0.6),
                 acgd_no_self_bc=runs(0.45, 0.4), gaifo_self_bc=runs(0.2, 0.2, diagnostics=gaifo),
                 gaifo_no_self_bc=runs(0.1, 0.1, diagnostics=gaifo))  # fmt: skip
    lines = against_paper.table2_section(table, str(tmp_path), "cpu", {})
    assert all(" holds" in line for line in lines if line.startswith("- "))
    assert not any(line.startswith("*") for line in lines)  # the paper's ordering holds: nothing to explain

    table["ucmr"]["gaifo_self_bc"] = table["ucmr"]["gaifo_no_self_bc"] = runs(0.0, 0.0, diagnostics=gaifo)
    table["ucmr"]["acgd_self_bc"] = runs(0.02, 0.04)  # a gap to ours far wider than the paper's
    (tmp_path / "reward_landscape_cpu_water.json").write_text(json.dumps(
        {"own_success_signal": {"true_negative_rate": 0.6, "balanced_accuracy": 0.75}}))  # fmt: skip
    text = "\n".join(against_paper.table2_section(table, str(tmp_path), "cpu", {}))
    assert "*GAIfO.*" in text and "100 % of the expert pairs and 98 % of the agent's" in text and "0.0012" in text
    assert "*ACGD.*" in text and "calls 40 % of the failed episodes successful" in text
    assert "*Self-BC.*" in text  # GAIfO with and without Self-BC tie at 0
    assert "*ResNet50.*" not in text and "*New cups.*" not in text  # those rows were not run


def test_the_new_cup_comparison_fails_only_when_the_new_cups_fall_more_than_the_spread():
    def cups(new: float) -> list[dict]:
        out = runs(0.8, 0.8)
        for r, final in zip(out, (0.5, 0.7)):  # the training cup: 60 ± 10 %
            r["test"]["success_rate"] = final
            r["test_other_cups"] = {"blue": {"success_rate": new}, "green": {"success_rate": new}}
        return out

    near = [c for c in against_paper.table2_comparisons(ucmr(self_bc=cups(0.55))) if c.name == "cups"][0]
    far = [c for c in against_paper.table2_comparisons(ucmr(self_bc=cups(0.1))) if c.name == "cups"][0]
    assert near.holds and not far.holds and "**does not hold**" in far.line()


def test_the_simple_cnn_note_appears_only_when_every_cnn_run_fails_and_says_whether_they_act_alike():
    def cnn(best: float, poured: list[float], variant: str = "self_bc") -> dict:
        out = runs(*[best] * len(poured))
        for r, ml in zip(out, poured):
            r["test"] |= {"in_target_ml": ml, "spilled_ml": 100.0}
        return {"simple_cnn": {variant: out}}

    alike = against_paper.simple_cnn_note(cnn(0.0, [199.2, 199.2]))
    assert "199 ml in the cup" in alike[0] and "the same to a tenth of a millilitre for every training seed" in alike[0]
    assert "the same to a tenth" not in against_paper.simple_cnn_note(cnn(0.0, [199.2, 150.0]))[0]
    assert against_paper.simple_cnn_note(cnn(0.1, [199.2, 199.2])) == []  # a run that succeeds: nothing to say
    # each method on the CNN is described on its own: ours all fail alike, ACGD fails differently, GAIfO succeeds
    both = cnn(0.0, [199.2, 199.2])
    both["simple_cnn"] |= cnn(0.0, [150.0, 120.0], "acgd_no_self_bc")["simple_cnn"]
    both["simple_cnn"] |= cnn(0.1, [199.2], "gaifo_self_bc")["simple_cnn"]
    (note,) = against_paper.simple_cnn_note(both)
    assert "Ours: none of its 2 runs" in note and "ACGD: none of its 2 runs" in note and "GAIfO" not in note
    assert "135 ml in the cup" in note and note.count("the same to a tenth") == 1
    idle = cnn(0.0, [0.0, 0.0], "acgd_self_bc")
    for r in idle["simple_cnn"]["acgd_self_bc"]:
        r["test"]["spilled_ml"] = 0.0
    assert "they never pour" in against_paper.simple_cnn_note(idle)[0] and "never pour" not in note


def test_the_audio_only_shortfall_is_explained_from_the_landscape_variants_when_they_are_measured(tmp_path):
    ours, single = runs(0.8, 0.6), {"image_reward_self_bc": runs(0.7, 0.6), "audio_reward_self_bc": runs(0.0, 0.05)}
    unmeasured = "\n".join(against_paper.table3_section(ours, single, str(tmp_path), "cpu"))
    assert "We have not measured why" in unmeasured

    def variant(auc: float, top: int) -> dict:
        return {"auc": auc, "successes_among_top_10": top, "mean_reward_success": 1.0, "mean_reward_failure": 0.5}

    landscape = tmp_path / "reward_landscape_cpu_water.json"
    landscape.write_text(json.dumps({"variants": {"multimodal": variant(0.9, 10), "image": variant(0.85, 9),
                                                  "audio": variant(0.55, 1)}}))  # fmt: skip
    measured = "\n".join(against_paper.table3_section(ours, single, str(tmp_path), "cpu"))
    assert "AUC 0.55 (image alone 0.85, the configured multimodal reward 0.9)" in measured
    assert "audio alone pays 9 failed episodes among its 10 best-paid" in measured
    assert "We have not measured why" not in measured
    landscape.write_text(json.dumps({"variants": {"multimodal": variant(0.9, 10), "image": variant(0.85, 9),
                                                  "audio": variant(0.83, 8)}}))  # fmt: skip
    assert "we have not found it" in "\n".join(against_paper.table3_section(ours, single, str(tmp_path), "cpu"))


def test_multimodal_not_beating_image_only_is_explained_from_the_landscape_variants_when_they_are_measured(tmp_path):
    single = {"image_reward_self_bc": runs(0.7, 0.6)}
    beats = "\n".join(against_paper.table3_section(runs(0.8, 0.75), single, str(tmp_path), "cpu"))
    assert "Multimodal does not beat image only" not in beats  # the ordering holds: nothing to explain
    ours = runs(0.6, 0.5)
    assert "We have not measured why" in "\n".join(against_paper.table3_section(ours, single, str(tmp_path), "cpu"))

    def variant(auc: float, top: int) -> dict:
        return {"auc": auc, "successes_among_top_10": top}

    landscape = tmp_path / "reward_landscape_cpu_water.json"
    landscape.write_text(json.dumps({"variants": {"multimodal": variant(0.90, 10), "image": variant(0.93, 9)}}))
    measured = "\n".join(against_paper.table3_section(ours, single, str(tmp_path), "cpu"))
    assert "image term alone ranks a successful episode above a failed one with AUC 0.93" in measured
    assert "adds no separation the image term lacks" in measured and "We have not measured why" not in measured
    landscape.write_text(json.dumps({"variants": {"multimodal": variant(0.95, 10), "image": variant(0.80, 5)}}))
    assert "does not explain it" in "\n".join(against_paper.table3_section(ours, single, str(tmp_path), "cpu"))


def test_a_pairs_table_says_which_orderings_hold_and_that_a_reversal_is_not_explained_yet():
    held = against_paper.pairs_section([("ours", "ACGD", runs(0.8, 0.7), runs(0.3, 0.4), 81.19, 45.54)])
    assert held[-1].startswith("- ours above ACGD") and held[-1].endswith("holds")
    assert not any("not measured" in line for line in held)
    mixed = against_paper.pairs_section([
        ("10 %, multimodal", "10 %, image only", runs(0.8), runs(0.2), 86.13, 55.45),
        ("50 %, multimodal", "50 %, image only", runs(0.1), runs(0.6), 84.16, 50.5),
    ])  # fmt: skip
    assert ["holds" in line for line in mixed if line.startswith("- ")] == [True, False]
    assert "Why this differs: not measured on this task." in mixed[-1]
    assert against_paper.pairs_section([("a", "b", runs(0.5), None, 1, 0)]) == []  # a part not run: no section


def test_the_new_cup_reason_says_where_the_water_went_in_each_cup():
    def outcome(rate, in_ml, spilled):
        return {"success_rate": rate, "in_target_ml": in_ml, "spilled_ml": spilled}

    two = [{"test": outcome(0.6, 170.0, 2.0), "test_other_cups": {"blue_tall": outcome(0.0, 20.0, 30.0)}},
           {"test": outcome(0.4, 150.0, 4.0), "test_other_cups": {"blue_tall": outcome(0.1, 40.0, 10.0)}}]  # fmt: skip
    text = against_paper.cup_outcomes(two)
    assert "white_200ml (training), r 3.5 × h 5.2 cm: 50 % success, 160 ml in the cup, 3 ml spilled" in text
    assert "blue_tall, r 3.0 × h 7.5 cm: 5 % success, 30 ml in the cup, 20 ml spilled" in text


def test_the_search_reason_tells_a_policy_below_a_better_paid_success_from_one_on_the_reward_maximum(tmp_path):
    def landscape(mean_rewards):
        rows = [{"run": f"r{i}", "successes": "0/16", "mean_reward": m, "best_success_reward": 5.0}
                for i, m in enumerate(mean_rewards)]  # fmt: skip
        variants = {"multimodal": {"auc": 0.95, "successes_among_top_10": 9}}
        (tmp_path / "reward_landscape_cpu_sand.json").write_text(json.dumps({"trained_policies": rows,
                                                                              "variants": variants}))  # fmt: skip
        return against_paper.search_reason("sand", str(tmp_path), "cpu")

    below = landscape([3.0, 4.0])
    assert len(below) == 1 and "AUC 0.95" in below[0] and "`r1` 0/16 (4.00)" in below[0]
    assert "did not find: the search falls short" in below[0]
    assert "the reward pays what they do" in landscape([3.0, 5.5])[0]
    assert against_paper.search_reason("sand", str(tmp_path / "none"), "cpu") == []


def test_a_self_bc_pair_whose_runs_are_the_same_is_called_one_experiment_not_an_ablation():
    same = {"pool_size": 64.0, "reward_mean": 1e-7}
    pair = dict(gaifo_self_bc=runs(0.0, 0.02, diagnostics=same), gaifo_no_self_bc=runs(0.0, 0.02, diagnostics=same))
    text = "\n".join(against_paper.self_bc_never_trained({"generic": pair}))
    assert "GAIfO on the ResNet50 stand-in (it ended at 64–64 pairs)" in text and "one experiment" in text
    # a different last iteration (Self-BC trained and emptied the pool) or test outcome: an ablation
    for other in (
        runs(0.0, 0.02, diagnostics={**same, "pool_size": 12.0}),
        runs(0.0, 0.02, final=0.4, diagnostics=same),
    ):
        assert against_paper.self_bc_never_trained({"generic": {**pair, "gaifo_no_self_bc": other}}) == []
    assert against_paper.self_bc_never_trained({"ucmr": {"gaifo_self_bc": pair["gaifo_self_bc"]}}) == []
    # the same test outcome but another validation history is another run
    assert (
        against_paper.self_bc_never_trained({"generic": {**pair, "gaifo_no_self_bc": runs(0.0, 0.5, diagnostics=same)}})
        == []
    )


def test_a_stand_in_that_beats_a_method_scoring_0_on_ucmr_is_called_a_failure_on_both_not_a_better_encoder(tmp_path):
    table = {"ucmr": dict(self_bc=runs(0.9, 0.8), gaifo_self_bc=runs(0.0, 0.0)),
             "generic": dict(self_bc=runs(0.1, 0.0), gaifo_self_bc=runs(0.04, 0.0, final=0.01))}  # fmt: skip
    text = "\n".join(against_paper.table2_section(table, str(tmp_path), "cpu", {}))
    assert "UCMR encoder, GAIfO with Self-BC above ResNet50 stand-in, GAIfO with Self-BC" in text
    assert "*GAIfO on the ResNet50 stand-in.*" in text and "with Self-BC 2.0 % best, 1.0 % final" in text
    assert "without Self-BC" not in text.split("*GAIfO on the ResNet50 stand-in.*")[1]  # not run: not named
    assert "*ResNet50.*" not in text  # ours on UCMR beats ours on the stand-in: nothing else to explain
    table["generic"]["self_bc"] = runs(0.95, 0.95)  # the stand-in beating a method that works on UCMR
    text = "\n".join(against_paper.table2_section(table, str(tmp_path), "cpu", {}))
    assert "*ResNet50.*" in text and "*ours on the ResNet50 stand-in.*" not in text
