# `pre-commit install` (from `pip install -e ".[dev]"`) runs these before each commit: the same ruff,
# at the version pinned in pyproject.toml, that `make lint` runs. The hooks call the project's venv
# rather than a hook repository, so they need no download and cannot drift from CI's ruff.
minimum_pre_commit_version: "4.0"
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
        require_serial: true
