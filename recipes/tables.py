"""The policy tables (II, III, IV, Fig. 9) rendered from their parts' JSON under `results/`: pure
functions of those files, so a committed table re-renders byte-identical from its JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from recipes import against_paper, policy_results
from recipes.parts import (
    ENCODER_LABELS,
    PAPER_QUANTITATIVE,
    PAPER_SAND,
    PARTS,
    ROW_LABELS,
    TABLE2_COLUMNS,
    TABLE2_PAPER,
    TASK,
    Part,
)


def _source(path: Path, data: dict, part: Part, scale: str) -> str:
    """A table's "From:" line for one part JSON."""
    return f"`{path}` (`{data['command']}`)"


def _cell(runs: list[dict] | None, key, applies: bool = True) -> str:
    if not applies:
        return "-"
    if not runs:
        return "not run"
    values = np.array([key(r) for r in runs], float) * 100
    return f"{values.mean():.1f} ± {values.std():.1f}"


def applies(row: str, variant: str) -> bool:
    """GAIfO's discriminator reads the policy's features: it has no end-to-end CNN row."""
    return not (row == "simple_cnn" and variant.startswith("gaifo"))


def table2_markdown(results_dir: str, scale: str) -> str:
    """Table II from the part JSONs (pure: reads only them): best validation success, the paper's measure,
    and the final policy's test success beside it."""
    runs: dict[str, dict[str, list[dict]]] = {row: {} for row in ROW_LABELS}
    sources, parts = [], {}
    for part in PARTS.values():
        path = part.out(results_dir, scale).with_suffix(".json")
        if part.name.startswith("table2") and path.exists():
            data = json.loads(path.read_text())
            runs[part.row].update(data["runs"])
            sources.append(_source(path, data, part, scale))
            parts[part.name] = data
    header = "| encoder | measure | " + " | ".join(TABLE2_COLUMNS) + " |"
    lines = [
        f"# Table II at {scale} scale: pouring water, best and final success % (mean ± std over seeds)",
        "",
        "Best: the best validation success during training (the paper's measure); final: the final policy on",
        "the test seeds. Methods: ours (multimodal reward), ACGD (image reward, demo-state curriculum with its",
        "own-reward success signal), GAIfO (discriminator reward); each with and without Self-BC.",
        f"Encoders: UCMR; {ENCODER_LABELS['generic']} (ImageNet weights cannot be fetched here); a simple",
        "3-layer CNN trained end to end with the policy (its reward still sees through UCMR; not in the paper's",
        "table, GAIfO needs a frozen encoder).",
        "",
        header,
        "|---|---|" + "--:|" * len(TABLE2_COLUMNS),
    ]
    measures = {"best": lambda r: r["best_val_success"], "final": lambda r: r["test"]["success_rate"]}
    for enc, label in ROW_LABELS.items():
        got = runs[enc]
        for name, key in measures.items():
            cells = [_cell(got.get(c), key, applies(enc, c)) for c in TABLE2_COLUMNS]
            lines.append(f"| {label} | {name} | " + " | ".join(cells) + " |")
        paper = TABLE2_PAPER.get(enc)
        if paper:
            lines.append(f"| {label} | paper best | " + " | ".join(f"{paper[c]}" for c in TABLE2_COLUMNS) + " |")
    general = runs["ucmr"]
    cells = []
    for c in TABLE2_COLUMNS:
        got = general.get(c)
        if got and all("test_other_cups" in r for r in got):
            cells.append(_cell(got, lambda r: np.mean([v["success_rate"] for v in r["test_other_cups"].values()])))
        else:
            cells.append("-" if not policy_results.has_self_bc(c) else "not run")
    lines.append("| UCMR | generalization (final, two new cups) | " + " | ".join(cells) + " |")
    lines.append(
        "| UCMR | generalization, paper best | "
        + " | ".join(str(policy_results.PAPER_GENERALIZATION.get(c, "-")) for c in TABLE2_COLUMNS)
        + " |"
    )
    lines += against_paper.table2_section(runs, results_dir, scale, _part(results_dir, scale, "table3")[0])
    lines += encoder_builds_section(parts)
    lines += acgd_thresholds_section(parts, results_dir, scale)
    lines += ["", WALL_TIME_HEADER, "", *[_wall_time(name, data) for name, data in parts.items()]]
    lines += ["", "From:", "", *[f"- {s}" for s in sources]]
    return "\n".join(lines) + "\n"


def _part(results_dir: str, scale: str, name: str) -> tuple[dict, str | None, dict | None]:
    """A part's runs, its "From:" line and its whole JSON; ({}, None, None) when it has not run."""
    path = PARTS[name].out(results_dir, scale).with_suffix(".json")
    if not path.exists():
        return {}, None, None
    data = json.loads(path.read_text())
    return data["runs"], _source(path, data, PARTS[name], scale), data


def table3_markdown(results_dir: str, scale: str) -> str:
    """Table III from the part JSONs: the multimodal reward (Table II's ours with Self-BC) vs one modality."""
    ours, ours_src, _ = _part(results_dir, scale, "table2_ours")
    single, single_src, _ = _part(results_dir, scale, "table3")
    rows = [
        ("multimodal (Eq. 4)", ours.get("self_bc"), policy_results.PAPER_BEST["self_bc"]),
        ("image only", single.get("image_reward_self_bc"), policy_results.PAPER_SINGLE_MODAL),
        ("audio only", single.get("audio_reward_self_bc"), policy_results.PAPER_SINGLE_MODAL),
    ]
    lines = [
        f"# Table III at {scale} scale: reward ablation, pouring water, UCMR encoder, with Self-BC",
        "",
        "Best: best validation success during training (the paper's measure); final: the final policy on the",
        "test seeds; mean ± std over seeds. The paper reports one single-modal number without saying which",
        "modality it kept; it stands beside both.",
        "",
        "| reward | best % | final % | paper best % |",
        "|---|--:|--:|--:|",
    ]
    for label, runs, paper in rows:
        best = _cell(runs, lambda r: r["best_val_success"])
        final = _cell(runs, lambda r: r["test"]["success_rate"])
        lines.append(f"| {label} | {best} | {final} | {paper} |")
    lines += against_paper.table3_section(ours.get("self_bc"), single, results_dir, scale)
    lines += ["", "From:", "", *[f"- {s}" for s in (ours_src, single_src) if s]]
    return "\n".join(lines) + "\n"


WALL_TIME_HEADER = ("Wall time per part (its runs summed, 2 side by side on 2 cores; a median run far below the mean "
                    "marks runs slowed by other work on the machine):")  # fmt: skip


def _wall_time(name: str, data: dict) -> str:
    run_s = [r.get("train_s", 0.0) for v in data["runs"].values() for r in v]
    line = f"- {name}: {sum(run_s) / 60:.0f} min of runs"
    if run_s:
        line += f" (median run {np.median(run_s) / 60:.0f} min)"
    if "wall_s_this_call" in data:
        line += f"; the call that wrote it {data['wall_s_this_call'] / 60:.0f} min"
    if built := data.get("inputs_built_s"):
        line += ", after building " + ", ".join(f"{k.removesuffix('_s')} ({v / 60:.0f} min)" for k, v in built.items())
    return line


def encoder_builds_section(parts: dict[str, dict]) -> list[str]:
    """Where a table's parts used more than one build of the same encoder config (rebuilt in a later
    session, whose outputs/ did not survive), which part used which: a gap between such parts includes
    the rebuild's. A build is its path and weights fingerprint; parts from before fingerprints were
    recorded count as one unfingerprinted build per path."""
    builds: dict[str, dict[tuple, list[str]]] = {}
    for name, data in parts.items():
        key = (data.get("encoder_path"), data.get("encoder_fingerprint"))
        builds.setdefault(PARTS[name].encoder, {}).setdefault(key, []).append(name)
    lines = []
    for encoder, by_build in builds.items():
        if len(by_build) < 2:
            continue
        used = "; ".join(
            f"`{path}` ({f'weights {fp[:12]}' if fp else 'weights not fingerprinted'}): {', '.join(names)}"
            for (path, fp), names in by_build.items()
        )
        lines.append(f"- {ROW_LABELS[encoder]}: {used}")
    if not lines:
        return []
    return ["", "Encoder builds: these parts ran on different builds of the same encoder config (rebuilt on a "
            "dataset collected again and labelled by the labeler of its time), so a gap between them includes "
            "the rebuild's:", "", *lines]  # fmt: skip


def acgd_thresholds_section(parts: dict[str, dict], results_dir: str, scale: str) -> list[str]:
    """The success threshold each ACGD part's curriculum ran with, and how well it told success from failure
    on validation episodes where the report it was chosen from is committed (its `own_success_signal`)."""
    lines = []
    for name, data in parts.items():
        part = PARTS[name]
        configs = [data.get("train_configs", {}).get(v) for v in part.variants if v.startswith("acgd")]
        if not configs or configs[0] is None:
            continue
        threshold = configs[0]["curriculum"]["success_image_sim"]
        report = part.landscape_report(results_dir, scale) or against_paper.landscape_path(results_dir, scale, TASK)
        line = f"- {name}: {threshold}"
        signal = json.loads(report.read_text()).get("own_success_signal") if report.exists() else None
        if signal and signal["threshold"] == threshold:
            line += (f" (balanced accuracy {100 * signal['balanced_accuracy']:.0f} %; it calls "
                     f"{100 * signal['true_positive_rate']:.0f} % of the successful and "
                     f"{100 * (1 - signal['true_negative_rate']):.0f} % of the failed episodes successful; "
                     f"`{report}`)")  # fmt: skip
        lines.append(line)
    if not lines:
        return []
    return ["", "ACGD's success threshold (its curriculum counts an episode as a success when the last step's image",
            "similarity to the demos reaches it; chosen on validation episodes, in the features of the encoder its",
            "reward uses):", "", *lines]  # fmt: skip


def _rows_table(title: str, header: str, rows: list[tuple[str, list[dict] | None, float]], sources,
                ordering: list[str], parts: dict[str, dict], results_dir: str, scale: str) -> str:  # fmt: skip
    lines = [
        f"# {title}",
        "",
        "Best: best validation success during training (the paper's measure); final: the final policy on the",
        "test seeds; mean ± std over seeds.",
        "",
        f"| {header} | best % | final % | paper best % |",
        "|---|--:|--:|--:|",
    ]
    for label, runs, paper in rows:
        best = _cell(runs, lambda r: r["best_val_success"])
        final = _cell(runs, lambda r: r["test"]["success_rate"])
        lines.append(f"| {label} | {best} | {final} | {paper} |")
    lines += ordering
    lines += encoder_builds_section(parts)
    lines += acgd_thresholds_section(parts, results_dir, scale)
    if parts:
        lines += ["", WALL_TIME_HEADER, "", *[_wall_time(name, data) for name, data in parts.items()]]
    lines += ["", "From:", "", *[f"- {s}" for s in sources if s]]
    return "\n".join(lines) + "\n"


def _row_pairs(rows: list[tuple[str, list[dict] | None, float]]) -> list[tuple]:
    """Consecutive rows (a, b) as the comparisons `against_paper.pairs_section` reads: the paper has a above b."""
    return [(a, b, runs_a, runs_b, paper_a, paper_b)
            for (a, runs_a, paper_a), (b, runs_b, paper_b) in zip(rows[::2], rows[1::2])]  # fmt: skip


def fig9_markdown(results_dir: str, scale: str) -> str:
    """Quantitative pouring (success: within +-5 ml of the target) from the three fig9 parts."""
    rows, sources, parts, reasons, unmeasured = [], [], {}, [], []
    for f, (multi, image) in sorted(PAPER_QUANTITATIVE.items()):
        name, target = f"fig9_quantitative_{round(100 * f)}", f"{round(100 * f)} %"
        runs, src, data = _part(results_dir, scale, name)
        rows += [(f"{target}, multimodal", runs.get("self_bc"), multi),
                 (f"{target}, image only", runs.get("image_reward_self_bc"), image)]  # fmt: skip
        sources.append(src)
        if data is not None:
            parts[name] = data
            pct = str(round(100 * f))
            found = against_paper.search_reason("quantitative", results_dir, scale, pct)
            reasons += [*against_paper.unsolvable_reason("quantitative", results_dir, scale, pct), *found]
            unmeasured += [] if found else [target]
    if reasons:
        if unmeasured:
            reasons.append(f"*{' and '.join(unmeasured)}:* the search has not been measured at "
                           f"{'these targets' if len(unmeasured) > 1 else 'this target'}.")  # fmt: skip
    return _rows_table(
        f"Fig. 9 at {scale} scale: quantitative pouring to 10 / 50 / 100 % of the 200 ml cup, with Self-BC",
        "target, reward", rows, sources, against_paper.pairs_section(_row_pairs(rows), reasons), parts,
        results_dir, scale,
    )  # fmt: skip


def table4_markdown(results_dir: str, scale: str) -> str:
    runs, src, data = _part(results_dir, scale, "table4_sand")
    paper = dict(PAPER_SAND)
    rows = [("ours with Self-BC", runs.get("self_bc"), paper["self_bc"]),
            ("ACGD without Self-BC", runs.get("acgd_no_self_bc"), paper["acgd_no_self_bc"])]  # fmt: skip
    reasons = [*against_paper.unsolvable_reason("sand", results_dir, scale),
               *against_paper.search_reason("sand", results_dir, scale)]  # fmt: skip
    ordering = against_paper.pairs_section(_row_pairs(rows), reasons)
    return _rows_table(f"Table IV at {scale} scale: pouring sand, UCMR encoder", "method", rows, [src], ordering,
                       {"table4_sand": data} if data else {}, results_dir, scale)  # fmt: skip


TABLES = {"table2": table2_markdown, "table3": table3_markdown, "fig9": fig9_markdown, "table4": table4_markdown}
TABLE_TASKS = {"table2": TASK, "table3": TASK, "fig9": "quantitative", "table4": "sand"}


def table_path(results_dir: str, name: str, scale: str) -> Path:
    return Path(results_dir) / f"{name}_{scale}_{TABLE_TASKS[name]}.md"


def write_tables(results_dir: str, scale: str) -> list[Path]:
    written = []
    for name, render in TABLES.items():
        out = table_path(results_dir, name, scale)
        out.write_text(render(results_dir, scale))
        written.append(out)
    return written
