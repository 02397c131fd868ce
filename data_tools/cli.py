"""The one command-line helper of data_tools and recipes: process setup, draccus configs, one-line errors.

Every entry point imports this module before torch (in recipes: as their first import, kept first
by an `isort: split`) and runs through `run_cli`:
  * importing it sets `OMP_WAIT_POLICY=PASSIVE` unless the environment says otherwise, so idle
    OpenMP threads sleep instead of spinning: on a small shared CPU box spinning threads slowed
    training steps up to 10x. OpenMP reads the variable once, when torch loads it, so it must be set
    before; this module imports nothing that loads OpenMP;
  * `parse_config` parses a draccus dataclass (`--config_path` YAML presets, nested `--a.b=` keys;
    unknown keys are errors) and turns draccus' exceptions into one `ConfigError` line that names
    the bad key, keeping `SystemExit` for `--help`;
  * `run_cli` prints bad input (`known_errors`) as `error: ...` with exit code 2, not a traceback.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from data_tools.schema import DataToolsError  # noqa: E402


class ConfigError(DataToolsError):
    """A command line or preset that does not match the config dataclass."""


def parse_config[T](config_class: type[T], argv: list[str] | None = None) -> T:
    import draccus

    args = list(sys.argv[1:] if argv is None else argv)
    try:
        return draccus.parse(config_class, args=args, exit_on_error=False)
    except SystemExit:
        raise
    except Exception as err:  # draccus raises several types (DecodingError, argparse errors, ...)
        parts, cause = [], err
        while cause is not None:  # draccus wraps our own __post_init__ errors: show the innermost too
            parts.append(" ".join(line.strip() for line in str(cause).strip().splitlines()))
            cause = cause.__cause__ or cause.__context__
        raise ConfigError(f"{config_class.__name__}: " + " <- ".join(p for p in parts if p)) from err


def provenance() -> dict:
    """The commit a result is made from, and the files that differed from it (`git status`): stored in each
    result JSON beside its resolved config. Outside a git checkout: {"commit": None}."""
    import subprocess

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, check=True).stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        changed = [line[3:] for line in git("status", "--porcelain", "--untracked-files=no").splitlines()]
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None}
    return {"commit": commit, "uncommitted_changes": changed}


def command_line(script: str, argv: list[str] | None) -> str:
    """How a result was made, as its JSON records it: the console script and its arguments."""
    import shlex

    return " ".join([script, *map(shlex.quote, sys.argv[1:] if argv is None else argv)])


def write_result(result: dict, out: str | Path, render=None) -> dict:
    """A committed result: `<out>.json`, with the commit it was made from (`provenance`) added, and
    `<out>.md` = `render(result)` where a renderer is given (a pure function of the JSON)."""
    import json

    path = Path(out)
    result = {**result, **provenance()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.with_suffix(".json").write_text(json.dumps(result, indent=1) + "\n")
    if render is not None:
        path.with_suffix(".md").write_text(render(result))
    return result


def known_errors() -> tuple[type[Exception], ...]:
    """Errors that mean bad input, not a bug: shown as one line, not a traceback."""
    from ucmr_policy.audio.labeler import LabelerError

    return DataToolsError, LabelerError


def run_cli(config_class: type, body, argv: list[str] | None = None) -> int:
    """Entry-point main: parse the config, run `body(cfg)`; bad input -> `error: ...`, exit code 2."""
    import logging

    from data_tools import quiet_third_party

    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(message)s")
    errors = known_errors()
    try:
        cfg = parse_config(config_class, argv)
        quiet_third_party()
        body(cfg)
    except errors as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    return 0
