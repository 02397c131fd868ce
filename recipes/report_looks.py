"""How many times each committed result has looked at its report seeds (docs/protocol.md).

A result's final policy is scored on *report* seeds once per committed result; every recipe run that
writes a result holding report numbers counts one look, in `report_looks.json` beside the result
(`results/report_looks.json` for the committed ones), and the result JSON stores its count. A count
above one says the numbers were seen before: whatever changed in between was not chosen on them only
if the docs say what was chosen on selection seeds instead.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

LOOKS_FILE = "report_looks.json"


def record_report_look(out: str | Path) -> int:
    """One more look at the report seeds for the result written to `out` (a path without suffix); its count."""
    out = Path(out)
    ledger = out.parent / LOOKS_FILE
    looks = json.loads(ledger.read_text()) if ledger.exists() else {}
    if not isinstance(looks, dict) or not all(isinstance(v, int) for v in looks.values()):
        raise ValueError(f"{ledger}: expected {{result name: looks}}, got {looks!r}")
    looks[out.name] = looks.get(out.name, 0) + 1
    ledger.parent.mkdir(parents=True, exist_ok=True)
    tmp = ledger.with_suffix(".tmp")
    tmp.write_text(json.dumps(dict(sorted(looks.items())), indent=2) + "\n")
    os.replace(tmp, ledger)  # a kill mid-write leaves the previous ledger whole
    return looks[out.name]
