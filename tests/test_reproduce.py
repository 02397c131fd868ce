"""The results pipeline: dvc.yaml is the parts table declared, and `ucmr-results-status` says which committed
results are current from the lock alone, intermediates under outputs/ absent (as in a fresh clone)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from recipes import dvc_stages, reproduce, results_status
from recipes.parts import PARTS

REPO = Path(__file__).resolve().parents[1]
DVC = shutil.which("dvc", path=str(Path(sys.executable).parent)) or shutil.which("dvc")
# dvc comes with the test extra; in CI its absence fails these tests instead of skipping them
NEEDS_DVC = pytest.mark.skipif(
    DVC is None and not os.environ.get("CI"), reason="dvc is not installed: pip install -e '.[pipeline]'"
)


def test_dvc_yaml_is_what_recipes_dvc_stages_declares():
    """Fails when a part, a config or an import changes without `ucmr-dvc-stages` being rerun."""
    assert (REPO / "dvc.yaml").read_text() == dvc_stages.dvc_yaml()


def test_a_stage_depends_on_every_module_its_command_can_import_and_no_other(tmp_path, monkeypatch):
    pkg = tmp_path / "recipes"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "entry.py").write_text("from . import near\n\ndef f():\n    import recipes.lazy\n")
    for name in ("near", "lazy", "unused"):
        (pkg / f"{name}.py").write_text("import numpy\n")
    monkeypatch.setattr(dvc_stages, "REPO", tmp_path)
    got = dvc_stages.code_closure(("recipes.entry",))
    assert got == ["recipes/__init__.py", "recipes/entry.py", "recipes/lazy.py", "recipes/near.py"]


def test_every_part_has_a_stage_reading_the_dataset_and_encoder_it_trains_on():
    stages = dvc_stages.stages("cpu")
    for part in PARTS.values():
        stage = stages[f"cpu_part_{part.name}"]
        rc = reproduce.results_config(reproduce.ReproduceConfig(), part)
        assert {rc.dataset_root, rc.encoder_path} <= set(stage["deps"])
        producers = {next(iter(o)): name for name, s in stages.items() for o in s["outs"]}
        assert producers[rc.dataset_root] == f"cpu_dataset_{part.task}"
        assert producers[str(Path(rc.encoder_path).parent)] == f"cpu_encoder_{part.encoder}_{part.task}"
        assert "recipes/policy_results.py" in stage["deps"] and "ucmr_policy/rl/train.py" in stage["deps"]
        if part.landscape:
            assert producers[str(part.landscape_report("results", "cpu"))] == f"cpu_landscape_{part.landscape}"


def test_unknown_parts_and_scales_are_named_in_one_error():
    with pytest.raises(ValueError, match=r"scale must be one of.*; unknown part 'table9'"):
        reproduce.ReproduceConfig(scale="gpu", part="table9")


def test_a_part_whose_inputs_are_missing_names_the_stage_that_builds_them(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert reproduce.main(["--part=table2_gaifo"]) == 2  # one line, no traceback, nothing written
    assert not (tmp_path / "results").exists()


# -- the status of committed results, from a copy of the checkout -------------------------------------------
def _checkout_copy(dest: Path) -> Path:
    """The tracked files of this working tree (as they are now) in a git repository of their own."""
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                           text=True, check=True).stdout.split()  # fmt: skip
    for name in files:
        if (REPO / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dest / name)
    for args in (["init", "-q"], ["add", "-A"], ["-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "t"]):
        subprocess.run(["git", *args], cwd=dest, check=True, capture_output=True)
    return dest


def _record_every_cpu_stage(root: Path) -> None:
    """What `dvc commit -f` records for every cpu stage, as if each had just run (its steps without the run
    cache, which is all a cache: false stage has); the intermediates exist only while it records them."""
    from dvc.repo import Repo

    for stage in dvc_stages.stages("cpu").values():
        for out in [*stage["deps"], *(next(iter(o)) for o in stage["outs"])]:
            if out.startswith("outputs/") and not (root / out).exists():
                (root / out).mkdir(parents=True)
                (root / out / "placeholder").write_text(out)
    with Repo(str(root)) as repo:
        stages = [stage for stage in repo.index.stages if stage.name.startswith("cpu_")]
        for stage in stages:
            stage.save(run_cache=False)
        stages[0].dvcfile.dump_stages(stages, update_pipeline=False)
    shutil.rmtree(root / "outputs")  # as in a fresh clone


def _stale(root: Path) -> dict[str, list[str]]:
    stages = results_status.report(root)["stages"]
    return {name: s["reasons"] for name, s in stages.items() if not s["current"]}


@NEEDS_DVC
def test_a_config_change_makes_exactly_the_results_that_depend_on_it_stale(tmp_path):
    root = _checkout_copy(tmp_path / "clone")
    assert set(_stale(root)) >= {"cpu_part_table2_acgd", "cpu_table1"}  # nothing recorded yet
    _record_every_cpu_stage(root)
    assert _stale(root) == {}  # outputs/ is gone: intermediates count as reproducible

    policy = root / "recipes/configs/policy_cpu.yaml"
    policy.write_text(policy.read_text() + "\n# a comment changes no value\n")
    assert _stale(root) == {}
    policy.write_text(policy.read_text().replace("episodes: ", "episodes: 1", 1))
    stale = _stale(root)
    parts = {f"cpu_part_{name}" for name in PARTS}
    landscapes = {f"cpu_landscape_{p.landscape}" for p in PARTS.values() if p.landscape}
    landscapes |= {f"cpu_landscape_{name}" for name in dvc_stages._target_landscapes()}  # the audio terms' evidence
    assert set(stale) == parts | landscapes | {"cpu_tables"}
    assert any("params recipes/configs/policy_cpu.yaml" in r for r in stale["cpu_part_table2_acgd"])
    assert "upstream cpu_part_table3 is stale" in stale["cpu_tables"]
    assert not {"cpu_table1", "cpu_ec2"} & set(stale)  # they never read the policy config


@NEEDS_DVC
def test_a_code_change_stales_the_stages_that_run_it_and_everything_downstream(tmp_path):
    root = _checkout_copy(tmp_path / "clone")
    _record_every_cpu_stage(root)
    table1 = root / "recipes/table1.py"
    table1.write_text(table1.read_text() + "\nX = 1\n")
    assert set(_stale(root)) == {"cpu_table1"}
    encoder = root / "recipes/train_encoder.py"  # the encoder a landscape reads lies inside its stage's run folder
    encoder.write_text(encoder.read_text() + "\nX = 1\n")
    stale = _stale(root)
    assert "upstream cpu_encoder_generic_water is stale" in stale["cpu_landscape_water_generic"]
    assert "upstream cpu_encoder_ucmr_sand is stale" in stale["cpu_part_table4_sand"]
    labeler = root / "ucmr_policy/audio/labeler.py"  # the datasets' labels: every result stands on them
    labeler.write_text(labeler.read_text() + "\nX = 1\n")
    stale = _stale(root)
    assert set(stale) == set(results_status.report(root)["stages"])
    assert "upstream cpu_dataset_sand is stale" in stale["cpu_landscape_sand"]
    committed = root / "results/table2_acgd_cpu_water.json"
    data = json.loads(committed.read_text())
    committed.write_text(json.dumps({**data, "edited": True}))  # a result edited after its stage wrote it
    assert "output results/table2_acgd_cpu_water.json modified" in _stale(root)["cpu_part_table2_acgd"]


def test_acgd_reads_its_success_threshold_from_the_landscape_report_on_the_encoder_it_runs_on(tmp_path):
    """A cosine threshold chosen on UCMR's features is not one on the generic encoder's (nor on sand's
    encoder): those ACGD parts take the threshold of their own landscape stage; the UCMR water ACGD part
    keeps the policy config's."""
    from data_tools.schema import DataToolsError

    results = str(tmp_path)
    generic = PARTS["table2_generic_acgd"]
    with pytest.raises(DataToolsError, match=r"reward_landscape_cpu_water_generic.json.*dvc repro cpu_landscape"):
        generic.train_flags(results, "cpu")
    generic.landscape_report(results, "cpu").write_text(json.dumps({"own_success_signal": {"threshold": 0.417}}))
    assert "--curriculum.success_image_sim=0.417" in generic.train_flags(results, "cpu")
    assert not any("success_image_sim" in f for f in PARTS["table2_acgd"].train_flags(results, "cpu"))
    for name, landscape in (("table2_cnn_acgd", "water_ucmr"), ("table4_sand", "sand")):
        assert PARTS[name].landscape_report(results, "paper").name == f"reward_landscape_paper_{landscape}.json"


def test_a_part_shows_the_paper_s_values_of_its_own_row_beside_its_results(monkeypatch):
    """The paper's ResNet50 row is 0 % throughout and it has no simple-CNN row: a part on those encoders
    must not show the UCMR row's values as its paper's."""
    monkeypatch.chdir(REPO)  # the committed results: the generic ACGD part's threshold report
    cfg = reproduce.ReproduceConfig()
    paper = {n: reproduce.results_config(cfg, PARTS[n]).paper_best
             for n in ("table2_acgd", "table2_generic_acgd", "table2_cnn_ours")}  # fmt: skip
    assert paper["table2_acgd"]["acgd_self_bc"] == 66.32
    assert paper["table2_generic_acgd"]["acgd_self_bc"] == 0.0 and paper["table2_cnn_ours"] == {}
