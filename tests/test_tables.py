"""The rendered tables: each committed one is its JSON rendered (byte for byte), every ± is a sample std over
the seeds the data hold, and docs/results.md, the reading of them, types no number and cites what exists."""

from __future__ import annotations

import functools
import json
import re
from pathlib import Path

import numpy as np
import pytest

from recipes import policy_results, rerender, stats, table1, tables
from recipes.parts import PARTS

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"
DOCS = REPO / "docs" / "results.md"


@functools.cache
def committed_renderings() -> dict[str, str]:
    """Every table these renderers own, rendered now from the committed JSON (paths as the tables cite them)."""
    import os

    cwd = os.getcwd()
    os.chdir(REPO)
    try:
        return {str(path): text for path, text in rerender.renderings("results", "cpu").items()}
    finally:
        os.chdir(cwd)


def owned_tables() -> list[str]:
    return sorted(committed_renderings())


@pytest.mark.parametrize("name", owned_tables())
def test_each_committed_table_is_its_json_rendered(name):
    assert (REPO / name).exists(), f"{name} is not committed: ucmr-rerender"
    assert committed_renderings()[name] == (REPO / name).read_text(), f"re-render: ucmr-rerender ({name})"


def test_every_result_family_has_a_committed_table():
    """A family whose pattern matches nothing would leave its renderer untested."""
    for pattern in rerender.FAMILIES:
        assert sorted(RESULTS.glob(pattern)), pattern


def test_table_one_and_every_part_are_among_the_tables_checked():
    assert "results/table1_cpu_sim_water.md" in owned_tables()
    for part in PARTS.values():
        if part.out(str(RESULTS), "cpu").with_suffix(".json").exists():
            assert f"{part.out('results', 'cpu')}.md" in owned_tables()


def test_mean_and_sample_std_and_one_seed_without_spread():
    assert stats.pm([0.2, 0.4, 0.9]) == f"50.0 ± {100 * np.std([0.2, 0.4, 0.9], ddof=1):.1f}" == "50.0 ± 36.1"
    assert stats.pm([0.5]) == "50.0" and stats.pm([]) == "n/a" and stats.pm([None, float("nan"), 1.0], 1) == "1.0"
    assert stats.mean_std([3.0]) == (3.0, None)


def cells(table: str, label: str) -> list[str]:
    """The cells after `label` (its first cells, " | "-joined) in the first row it starts."""
    row = next(line for line in table.splitlines() if line.startswith(f"| {label} |"))
    return [c.strip() for c in row.strip("|").split("|")][1 + label.count("|") :]


def part(results_dir: Path, name: str, runs: dict[str, list[dict]]) -> None:
    data = {"command": f"ucmr-reproduce --only=[{name}]", "runs": runs}
    PARTS[name].out(str(results_dir), "cpu").with_suffix(".json").write_text(json.dumps(data))


def run(best: float, final: float, moves=(0.0, 0.0), train_s: float = 600.0) -> dict:
    return {"best_val_success": best, "test": {"success_rate": final}, "train_s": train_s,
            "history": [{"success_rate": m} for m in moves]}  # fmt: skip


def test_a_three_seed_table_renders_the_sample_std_and_a_reversed_ordering(tmp_path):
    ours = [run(0.2, 0.1, (0.0, 0.5)), run(0.4, 0.1, (0.0, 0.2)), run(0.9, 0.4, (0.3, 0.2))]
    acgd = [run(0.6, 0.6), run(0.7, 0.6), run(0.8, 0.6)]
    part(tmp_path, "table4_sand", {"self_bc": ours, "acgd_no_self_bc": acgd})
    table = tables.table4_markdown(str(tmp_path), "cpu")
    assert cells(table, "ours with Self-BC")[:3] == [stats.pm([0.2, 0.4, 0.9]), stats.pm([0.1, 0.1, 0.4]),
                                                     stats.pm([0.5, 0.2, 0.1])]  # fmt: skip
    assert (
        cells(table, "ours with Self-BC")[0] == "50.0 ± 36.1"
        and cells(table, "ACGD without Self-BC")[0] == "70.0 ± 10.0"
    )
    assert "over 3 seeds" in table
    (line,) = [line for line in table.splitlines() if line.startswith("- ours with Self-BC above")]
    assert line.endswith("**reversed** (within the spread)")  # 50 vs 70, closer than 36.1
    assert "- table4_sand: 60 min of runs (median run 10 min)" in table


def test_a_one_seed_cell_has_no_spread_and_the_seed_counts_come_from_the_data(tmp_path):
    part(tmp_path, "table2_ours", {"self_bc": [run(0.8, 0.7)], "no_self_bc": [run(0.2, 0.2), run(0.4, 0.2)]})
    table = tables.table2_markdown(str(tmp_path), "cpu")
    assert cells(table, "UCMR | best")[:2] == ["80.0", "30.0 ± 14.1"]
    assert "1–2 seeds" in table.splitlines()[0]
    (line,) = [line for line in table.splitlines() if line.startswith("- ours with Self-BC above ours without")]
    assert "1 vs 2 seeds" in line and line.endswith(": holds")  # 80 vs 30 ± 14.1


def test_a_part_table_and_table_one_render_sample_std_from_the_per_seed_values():
    data = json.loads((RESULTS / "policy_cpu_water.json").read_text())
    finals = [r["test"]["success_rate"] for r in data["runs"]["self_bc"]]
    assert cells(policy_results.markdown(data), "self_bc")[0] == f"{100 * np.mean(finals):.1f} ± " \
        f"{100 * np.std(finals, ddof=1):.1f}"  # fmt: skip
    res = json.loads((RESULTS / "table1_cpu_sim_water.json").read_text())
    res["rows"][1]["acc_mixed"] = [0.9, 0.8, 0.7]
    assert cells(table1.markdown(res), "Net2")[2] == "80.00 ± 10.00"
    committed = json.loads((RESULTS / "table1_cpu_sim_water.json").read_text())
    assert "holds" in table1._ordering(committed) and "does not hold" not in table1._ordering(committed)
    res["rows"][0]["acc_mixed"], res["rows"][2]["acc_mixed"] = [0.85] * 3, [0.99] * 3  # Net1 above Net2, Net3 top
    assert "does not hold" in table1._ordering(res)


def test_identical_runs_with_and_without_self_bc_are_listed_with_their_pool():
    same = [{"seed": 0, "test": {"success_rate": 0.0}, "last_iteration": {"pool_size": 64.0}}]
    other = [{"seed": 0, "test": {"success_rate": 0.1}, "last_iteration": {"pool_size": 64.0}}]
    lines = tables.identical_self_bc_section({"generic": {"gaifo_self_bc": same, "gaifo_no_self_bc": same}})
    assert lines[-1].startswith("- GAIfO, ") and lines[-1].endswith(" 64–64")
    assert tables.identical_self_bc_section({"generic": {"gaifo_self_bc": same, "gaifo_no_self_bc": other}}) == []


def test_a_table_says_which_parts_ran_on_a_rebuilt_encoder():
    """Two parts on one unfingerprinted build say nothing; a part on a fingerprinted rebuild at the same
    path is named beside the others, per encoder."""
    old = {"encoder_path": "outputs/reproduce/cpu/encoder_generic/encoder", "encoder_fingerprint": None}
    ucmr = {"encoder_path": "outputs/encoder_cpu_v2/encoder"}
    parts = {"table2_ours": ucmr, "table2_acgd": ucmr, "table2_generic_ours": old}
    assert tables.encoder_builds_section(parts) == []
    rebuilt = {**old, "encoder_fingerprint": "0123456789abcdef"}
    text = "\n".join(tables.encoder_builds_section({**parts, "table2_generic_gaifo": rebuilt}))
    assert "weights 0123456789ab): table2_generic_gaifo" in text and "): table2_generic_ours" in text
    assert "table2_ours" not in text  # the UCMR parts share one build


def test_each_acgd_part_s_threshold_is_listed_with_its_own_success_signal_where_measured_at_it(tmp_path):
    curriculum = {"curriculum": {"success_image_sim": 0.279}}
    generic = {"train_configs": {"acgd_self_bc": curriculum, "acgd_no_self_bc": curriculum}}
    parts = {"table2_generic_acgd": generic, "table2_ours": {"train_configs": {"self_bc": {}}}}
    signal = {"threshold": 0.279, "balanced_accuracy": 0.567, "true_positive_rate": 0.96, "true_negative_rate": 0.17}
    report = PARTS["table2_generic_acgd"].landscape_report(str(tmp_path), "cpu")
    report.write_text(json.dumps({"own_success_signal": signal}))
    (line,) = [x for x in tables.acgd_thresholds_section(parts, str(tmp_path), "cpu") if x.startswith("- ")]
    assert line.startswith("- table2_generic_acgd: 0.279;")
    assert re.findall(r"(\d+) %", line) == ["57", "96", "83"]  # balanced accuracy, successes and failures called
    report.write_text(json.dumps({"own_success_signal": {**signal, "threshold": 0.5}}))  # another threshold's report
    assert tables.acgd_thresholds_section(parts, str(tmp_path), "cpu")[-1] == "- table2_generic_acgd: 0.279"
    assert tables.acgd_thresholds_section({"table2_ours": parts["table2_ours"]}, str(tmp_path), "cpu") == []


# docs/results.md: the reading, by people. It cites `path` and `path.json: a.b.c`; it types no figure.
CODE = re.compile(r"`([^`]+)`")
ROW = re.compile(r"`([^`]+\.md)`, row `([^`]+)`")


def _resolve(data, key: str):
    for part in key.split("."):
        data = data[int(part)] if isinstance(data, list) else data[part]
    return data


def doc_problems(text: str) -> list[str]:
    problems = [f"a digit outside code quotes: {line!r}" for line in CODE.sub("", text).splitlines()
                if re.search(r"[0-9]", line)]  # fmt: skip
    for span in CODE.findall(text):
        path, _, key = span.partition(": ")
        if not re.fullmatch(r"(results|docs|recipes|ucmr_policy)/\S+\.\w+", path):
            continue
        if not (REPO / path).exists():
            problems.append(f"cites a missing file: {path}")
        elif key:
            try:
                _resolve(json.loads((REPO / path).read_text()), key)
            except (KeyError, IndexError, ValueError, TypeError):
                problems.append(f"cites a missing key: {span}")
    for path, row in ROW.findall(text):
        if (REPO / path).exists() and not any(
            x.startswith(f"| {row} |") for x in (REPO / path).read_text().splitlines()
        ):
            problems.append(f"cites a missing row: {path}, row {row!r}")
    return problems


def test_the_results_reading_types_no_number_and_cites_rows_and_keys_that_exist():
    text = DOCS.read_text()
    assert CODE.search(text) and ROW.search(text)
    assert doc_problems(text) == []


def test_the_doc_check_catches_a_typed_figure_a_missing_key_and_a_missing_row():
    assert len(doc_problems("It reaches 61 %.")) == 1
    assert doc_problems("`results/reward_landscape_cpu_water.json: variants.image.no_such_key`")
    assert doc_problems("`results/table3_cpu_water.md`, row `no such row`")
    assert not doc_problems("`results/reward_landscape_cpu_water.json: variants.image.auc`")


def test_one_comparison_serves_every_table():
    """Table II's verdicts and the EC² table's come from `stats.compare`: the same pair gets the same reading."""
    from recipes import against_paper, ec2_fewshot

    a, b = [60.0, 70.0, 80.0], [50.0, 55.0, 60.0]  # means 70 vs 55, sample stds 10 and 5: apart by more
    c = against_paper.Comparison("a", "b", 1.0, 0.0, tuple(a), tuple(b))
    assert (c.verdict, c.within_spread) == ("holds", False)
    assert ec2_fewshot.order(list(stats.mean_std(a)), list(stats.mean_std(b))) == "above"
    close = [62.0, 64.0, 66.0]  # mean 64: 6 below a's 70, closer than a's sample std 10
    c = against_paper.Comparison("a", "b", 1.0, 0.0, tuple(close), tuple(a))
    assert (c.verdict, c.within_spread) == ("reversed", True)
    assert ec2_fewshot.order(list(stats.mean_std(close)), list(stats.mean_std(a))) == "within the spread"
    assert stats.compare((1.0, None), (1.0, None)) == ("tied", False)


def test_every_table_says_which_audio_term_each_row_used():
    """Runs record `reward.audio_term` only when it is not Eq. 4's; an image-only reward has none."""
    from recipes.tables import audio_term, audio_terms_section

    assert audio_term({"reward": {"variant": "multimodal"}}).startswith("formants")
    assert audio_term({"reward": {"variant": "multimodal", "audio_term": "listening"}}).startswith("listening")
    assert audio_term({"reward": {"variant": "image", "audio_term": "listening"}}) == "none"
    lines = audio_terms_section({"p": {"train_configs": {"self_bc": {"reward": {"audio_term": "listening"}}}}})
    assert lines[-1].startswith("- p, self_bc: listening")
    for name in ("table2", "table3", "fig9", "table4"):  # the committed tables carry the section
        assert "Audio term of each row's reward:" in next(Path("results").glob(f"{name}_cpu_*.md")).read_text()
