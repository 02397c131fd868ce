"""Re-render every committed markdown table from its JSON: the policy tables, each part's `policy_results`
table and Table I. A table is a pure function of its JSON, so this changes nothing unless a renderer did.

    python -m recipes.rerender
"""

from __future__ import annotations

import json
from pathlib import Path

from recipes import policy_results, table1, tables


def renderings(results_dir: str = "results", scale: str = "cpu") -> dict[Path, str]:
    """Each table's path and its text rendered now: the four tables, each part (a JSON recording
    `train_configs`) and Table I (`table1_*.json`)."""
    out = {tables.table_path(results_dir, n, scale): render(results_dir, scale) for n, render in tables.TABLES.items()}
    for path in sorted(Path(results_dir).glob("*.json")):
        data = json.loads(path.read_text())
        if "train_configs" in data:
            out[path.with_suffix(".md")] = policy_results.markdown(data)
        elif path.name.startswith("table1_"):
            out[path.with_suffix(".md")] = table1.markdown(data)
    return out


if __name__ == "__main__":
    for md, text in renderings().items():
        md.write_text(text)
        print(md)
