"""One command form: every command the README and docs show is a `ucmr-*` console script parsed by draccus.

The scripts are `[project.scripts]` in pyproject.toml. A doc that names a script the package does not
install, a script whose target is missing or parses its flags some other way, a README table that
leaves a script out, or a doc that runs a recipe as `python recipes/x.py` / `python -m recipes.x`
fails here.
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
import io
import re
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SCRIPTS: dict[str, str] = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
SCRIPT_NAME = re.compile(r"(?<![\w-])ucmr-[a-z0-9]+(?:-[a-z0-9]+)*")
# A module or file run by hand instead of its console script.
OTHER_FORMS = re.compile(r"python3?\s+(?:-m\s+(?:recipes|data_tools)\.|(?:recipes|data_tools)/)")


def doc_paths() -> list[Path]:
    return [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def scripts_named(text: str) -> set[str]:
    return set(SCRIPT_NAME.findall(text))


def other_forms(text: str) -> list[str]:
    return [m.group(0) for m in OTHER_FORMS.finditer(text)]


def readme_table_scripts(readme: str) -> set[str]:
    """Scripts in the first column of the README's commands table (rows "| `ucmr-...` | ... |")."""
    return set(re.findall(r"^\| `(ucmr-[a-z0-9-]+)` \|", readme, flags=re.MULTILINE))


@pytest.mark.parametrize("path", doc_paths(), ids=lambda p: p.name)
def test_every_script_a_doc_names_is_installed(path):
    missing = scripts_named(path.read_text()) - set(SCRIPTS)
    assert not missing, f"{path.name} shows commands that pyproject.toml does not install: {sorted(missing)}"


@pytest.mark.parametrize("path", doc_paths(), ids=lambda p: p.name)
def test_docs_run_no_recipe_or_data_tool_by_hand(path):
    assert other_forms(path.read_text()) == []


def test_readme_lists_every_script_in_one_table():
    readme = (REPO / "README.md").read_text()
    assert readme_table_scripts(readme) == set(SCRIPTS)


def test_the_checks_see_what_they_guard():
    """The patterns catch each form they forbid, and a script name next to punctuation."""
    assert scripts_named("run `ucmr-train-encoder --x 1`, then ucmr-nope.") == {"ucmr-train-encoder", "ucmr-nope"}
    assert scripts_named("lerobot_policy_ucmr and ucmr_policy") == set()
    text = "python recipes/train_encoder.py --a 1\npython -m recipes.pipeline\npython3 -m data_tools.demo"
    assert len(other_forms(text)) == 3
    assert other_forms("python benchmarks/env_speed.py; ucmr-pipeline --scale tiny") == []
    assert readme_table_scripts("| `ucmr-demo` | rolls out |\n| `ucmr-x` | y |\n`ucmr-z` |") == {"ucmr-demo", "ucmr-x"}


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_script_target_parses_with_draccus(name, capsys):
    """The target imports, takes argv, and rejects an unknown flag through data_tools.cli (exit code 2,
    one line naming its config class), as a draccus config does; argparse would raise SystemExit."""
    module, function = SCRIPTS[name].split(":")
    main = getattr(importlib.import_module(module), function)
    assert callable(main)
    assert "argv" in inspect.signature(main).parameters
    # Called only once it is seen to parse through data_tools.cli: a main that ignores argv would run for real.
    assert re.search(r"\b(?:run_cli|parse_config)\(", inspect.getsource(main)), f"{name} does not parse with draccus"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(["--no_such_flag_anywhere=1"])
    assert code == 2
    assert re.match(r"error: \w+Config: .*no_such_flag_anywhere", err.getvalue())


def test_pipeline_refuses_an_unknown_scale():
    from recipes import pipeline

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert pipeline.main(["--scale=huge"]) == 2
    assert "huge" in err.getvalue()


def test_demo_configs_keep_their_flags():
    """The argparse flags of the demo commands became draccus fields of the same meaning."""
    from data_tools import cli
    from data_tools.demo import DemoDataConfig
    from recipes.demo import DemoConfig
    from recipes.pipeline import PipelineConfig

    demo = cli.parse_config(DemoConfig, ["--out", "x", "--episodes", "2", "--image_size", "32"])
    assert (demo.out, demo.episodes, demo.image_size) == ("x", 2, 32)
    data = cli.parse_config(DemoDataConfig, ["--out", "y", "--demos", "5", "--image_size", "48"])
    assert (data.out, data.demos, data.image_size) == ("y", 5, 48)
    pipe = cli.parse_config(PipelineConfig, ["--scale", "cpu", "--data", "d", "--out", "o", "--test_episodes", "7"])
    assert (pipe.scale, pipe.data, pipe.out, pipe.test_episodes) == ("cpu", "d", "o", 7)
