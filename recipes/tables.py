"""The policy tables (II, III, IV, Fig. 9) rendered from their parts' JSON under `results/`: pure functions of
those files, so a committed table re-renders byte-identical from its JSON. Numbers and mechanical comparisons
only; the reading of them is docs/results.md."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from recipes import against_paper, policy_results, stats
from recipes.parts import (
    ENCODER_LABELS,
    PAPER_QUANTITATIVE,
    PAPER_SAND,
    PARTS,
    ROW_LABELS,
    TABLE2_COLUMNS,
    TABLE2_PAPER,
    TASK,
    landscape_path,
)

MEASURES_LEGEND = ("Best: the best validation success during training (the paper's measure); final: the final "
                   "policy on the test seeds; largest validation move: a run's largest change of validation "
                   "success between consecutive evaluations.")  # fmt: skip


def best(run: dict) -> float:
    return run["best_val_success"]


def final(run: dict) -> float:
    return run["test"]["success_rate"]


def largest_validation_move(run: dict) -> float | None:
    h = [e["success_rate"] for e in run.get("history", [])]
    return max(abs(b - a) for a, b in zip(h, h[1:])) if len(h) > 1 else None


def _cell(runs: list[dict] | None, key, applies: bool = True) -> str:
    if not applies:
        return "-"
    return stats.pm([key(r) for r in runs]) if runs else "not run"


def applies(row: str, variant: str) -> bool:
    """GAIfO's discriminator reads the policy's features: it has no end-to-end CNN row."""
    return not (row == "simple_cnn" and variant.startswith("gaifo"))


def _part(results_dir: str, scale: str, name: str) -> tuple[dict, str | None, dict | None]:
    """A part's runs, its "From:" line and its whole JSON; ({}, None, None) when it has not run."""
    path = PARTS[name].out(results_dir, scale).with_suffix(".json")
    if not path.exists():
        return {}, None, None
    data = json.loads(path.read_text())
    return data["runs"], f"`{path}` (`{data['command']}`)", data


def _seeds(*cells: list[dict] | None) -> str:
    return stats.seeds_label(len(c) for c in cells if c)


def table2_markdown(results_dir: str, scale: str) -> str:
    """Table II from the part JSONs (pure: reads only them)."""
    runs: dict[str, dict[str, list[dict]]] = {row: {} for row in ROW_LABELS}
    sources, parts = [], {}
    for name, part in PARTS.items():
        got, src, data = _part(results_dir, scale, name) if name.startswith("table2") else ({}, None, None)
        if data is not None:
            runs[part.row].update(got)
            sources.append(src)
            parts[name] = data
    cells = [r for by_variant in runs.values() for r in by_variant.values()]
    lines = [
        f"# Table II at {scale} scale: pouring water, success % ({_seeds(*cells)})",
        "",
        MEASURES_LEGEND,
        "",
        "Methods: ours (multimodal reward), ACGD (image reward, demo-state curriculum with its own-reward success "
        "signal), GAIfO (discriminator reward); each with and without Self-BC. Encoders: UCMR; "
        f"{ENCODER_LABELS['generic']}; a simple 3-layer CNN trained end to end with the policy (its reward sees "
        "through UCMR; not in the paper's table; GAIfO needs a frozen encoder).",
        "",
        "| encoder | measure | " + " | ".join(TABLE2_COLUMNS) + " |",
        "|---|---|" + "--:|" * len(TABLE2_COLUMNS),
    ]
    measures = {"best": best, "final": final, "largest validation move": largest_validation_move}
    for enc, label in ROW_LABELS.items():
        for name, key in measures.items():
            row = [_cell(runs[enc].get(c), key, applies(enc, c)) for c in TABLE2_COLUMNS]
            lines.append(f"| {label} | {name} | " + " | ".join(row) + " |")
        if paper := TABLE2_PAPER.get(enc):
            lines.append(f"| {label} | paper best | " + " | ".join(f"{paper[c]}" for c in TABLE2_COLUMNS) + " |")
    row = []
    for c in TABLE2_COLUMNS:
        got = runs["ucmr"].get(c)
        if got and all("test_other_cups" in r for r in got):
            row.append(_cell(got, against_paper.new_cups_success))
        else:
            row.append("-" if not policy_results.has_self_bc(c) else "not run")
    paper_general = [str(policy_results.PAPER_GENERALIZATION.get(c, "-")) for c in TABLE2_COLUMNS]
    lines += ["| UCMR | generalization (final, two new cups) | " + " | ".join(row) + " |",
              "| UCMR | generalization, paper best | " + " | ".join(paper_general) + " |"]  # fmt: skip
    lines += against_paper.section(against_paper.table2_comparisons(runs))
    lines += identical_self_bc_section(runs)
    lines += _provenance(parts, results_dir, scale, sources)
    return "\n".join(lines) + "\n"


def table3_markdown(results_dir: str, scale: str) -> str:
    """Table III from the part JSONs: the multimodal reward (Table II's ours with Self-BC) vs one modality."""
    ours, ours_src, ours_part = _part(results_dir, scale, "table2_ours")
    single, single_src, single_part = _part(results_dir, scale, "table3")
    rows = [
        ("multimodal (Eq. 4)", ours.get("self_bc"), policy_results.PAPER_BEST["self_bc"]),
        ("image only", single.get("image_reward_self_bc"), policy_results.PAPER_SINGLE_MODAL),
        ("audio only", single.get("audio_reward_self_bc"), policy_results.PAPER_SINGLE_MODAL),
    ]
    lines = [
        f"# Table III at {scale} scale: reward ablation, pouring water, UCMR encoder, with Self-BC",
        "",
        f"{MEASURES_LEGEND} Cells: {_seeds(*[r for _, r, _ in rows])}. The paper reports one single-modal "
        "number without saying which modality it kept; it stands beside both.",
        "",
        "| reward | best % | final % | largest validation move % | paper best % |",
        "|---|--:|--:|--:|--:|",
    ]
    for label, runs, paper in rows:
        cells = [_cell(runs, key) for key in (best, final, largest_validation_move)]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
    lines += against_paper.section(against_paper.table3_comparisons(ours.get("self_bc"), single))
    parts = {name: data for name, data in (("table2_ours", ours_part), ("table3", single_part)) if data}
    lines += audio_terms_section(parts)
    lines += ["", "From:", "", *[f"- {s}" for s in (ours_src, single_src) if s]]
    return "\n".join(lines) + "\n"


def _rows_table(title: str, header: str, rows: list[tuple[str, list[dict] | None, float]], sources,
                parts: dict[str, dict], results_dir: str, scale: str) -> str:  # fmt: skip
    """A table of (label, runs, paper best) rows whose consecutive pairs are the paper's orderings (a above b)."""
    lines = [
        f"# {title}",
        "",
        f"{MEASURES_LEGEND} Cells: {_seeds(*[r for _, r, _ in rows])}.",
        "",
        f"| {header} | best % | final % | largest validation move % | paper best % |",
        "|---|--:|--:|--:|--:|",
    ]
    for label, runs, paper in rows:
        cells = [_cell(runs, key) for key in (best, final, largest_validation_move)]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {paper} |")
    pairs = [(a, b, ra, rb, pa, pb) for (a, ra, pa), (b, rb, pb) in zip(rows[::2], rows[1::2])]
    lines += against_paper.section(against_paper.pair_comparisons(pairs))
    lines += _provenance(parts, results_dir, scale, sources)
    return "\n".join(lines) + "\n"


def fig9_markdown(results_dir: str, scale: str) -> str:
    """Quantitative pouring (success: within +-5 ml of the target) from the three fig9 parts."""
    rows, sources, parts = [], [], {}
    for f, (multi, image) in sorted(PAPER_QUANTITATIVE.items()):
        name, target = f"fig9_quantitative_{round(100 * f)}", f"{round(100 * f)} %"
        runs, src, data = _part(results_dir, scale, name)
        rows += [(f"{target}, multimodal", runs.get("self_bc"), multi),
                 (f"{target}, image only", runs.get("image_reward_self_bc"), image)]  # fmt: skip
        sources.append(src)
        if data is not None:
            parts[name] = data
    title = f"Fig. 9 at {scale} scale: quantitative pouring to 10 / 50 / 100 % of the 200 ml cup, with Self-BC"
    return _rows_table(title, "target, reward", rows, sources, parts, results_dir, scale)


def table4_markdown(results_dir: str, scale: str) -> str:
    runs, src, data = _part(results_dir, scale, "table4_sand")
    paper = dict(PAPER_SAND)
    rows = [("ours with Self-BC", runs.get("self_bc"), paper["self_bc"]),
            ("ACGD without Self-BC", runs.get("acgd_no_self_bc"), paper["acgd_no_self_bc"])]  # fmt: skip
    return _rows_table(f"Table IV at {scale} scale: pouring sand, UCMR encoder", "method", rows, [src],
                       {"table4_sand": data} if data else {}, results_dir, scale)  # fmt: skip


def same_runs(runs_a: list[dict] | None, runs_b: list[dict] | None) -> bool:
    """Whether two variants' runs are equal to the last digit: each seed's test outcome, validation history and
    last-iteration diagnostics."""
    if not runs_a or not runs_b:
        return False

    def key(runs: list[dict]) -> list[tuple]:
        return [(r.get("seed"), r["test"], r.get("last_iteration"), r.get("best_val_success"), r.get("history"))
                for r in runs]  # fmt: skip

    return key(runs_a) == key(runs_b)


def identical_self_bc_section(runs: dict[str, dict[str, list[dict]]]) -> list[str]:
    """Each (encoder, method) whose runs with Self-BC equal those without, with the Self-BC pool they ended at."""
    lines = []
    for row, by_variant in runs.items():
        for method, prefix in against_paper.METHOD_PREFIXES.items():
            with_bc = by_variant.get(f"{prefix}self_bc")
            if same_runs(with_bc, by_variant.get(f"{prefix}no_self_bc")):
                pools = [r["last_iteration"].get("pool_size") for r in with_bc if r.get("last_iteration")]
                pools = [x for x in pools if x is not None]
                held = f": pool_size at the last iteration {min(pools):.0f}–{max(pools):.0f}" if pools else ""
                lines.append(f"- {method}, {ROW_LABELS[row]}{held}")
    if not lines:
        return []
    return ["", "Identical with and without Self-BC (each seed's test outcome, validations and last-iteration "
            "diagnostics):", "", *lines]  # fmt: skip


def audio_term(train_config: dict) -> str:
    """Which audio term a run's reward used, from its saved config (runs record `audio_term` only when it is
    not Eq. 4's formant cosine)."""
    reward = train_config.get("reward", {})
    if reward.get("variant") == "image" or train_config.get("method") == "gaifo":
        return "none"
    return {"listening": "listening (heard fill, docs/listening.md)"}.get(
        reward.get("audio_term", "formants"), "formants (Eq. 4's cosine)"
    )


def audio_terms_section(parts: dict[str, dict]) -> list[str]:
    """Per part and variant, the audio term of its reward (issue 29: every table says which a row used)."""
    lines = [
        f"- {name}, {variant}: {audio_term(config)}"
        for name, data in parts.items()
        for variant, config in data.get("train_configs", {}).items()
    ]
    return ["", "Audio term of each row's reward:", "", *lines] if lines else []


def _provenance(parts: dict[str, dict], results_dir: str, scale: str, sources) -> list[str]:
    lines = (
        audio_terms_section(parts) + encoder_builds_section(parts) + acgd_thresholds_section(parts, results_dir, scale)
    )
    if parts:
        lines += ["", "Wall time per part (its runs summed; 2 runs side by side on 2 cores):", ""]
        lines += [_wall_time(name, data) for name, data in parts.items()]
    return lines + ["", "From:", "", *[f"- {s}" for s in sources if s]]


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
    """Where a table's parts used more than one build of the same encoder config, which part used which. A build
    is its path and weights fingerprint; parts from before fingerprints were recorded count as one
    unfingerprinted build per path."""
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
    return ["", "Encoder builds: these parts ran on different builds of the same encoder config:", "", *lines]


def acgd_thresholds_section(parts: dict[str, dict], results_dir: str, scale: str) -> list[str]:
    """The success threshold each ACGD part's curriculum ran with and, where the reward landscape it was chosen
    from is committed with that threshold, its `own_success_signal` on validation episodes."""
    lines = []
    for name, data in parts.items():
        part = PARTS[name]
        configs = [data.get("train_configs", {}).get(v) for v in part.variants if v.startswith("acgd")]
        if not configs or configs[0] is None:
            continue
        threshold = configs[0]["curriculum"]["success_image_sim"]
        report = part.landscape_report(results_dir, scale) or landscape_path(results_dir, scale, TASK)
        line = f"- {name}: {threshold}"
        signal = json.loads(report.read_text()).get("own_success_signal") if report.exists() else None
        if signal and signal["threshold"] == threshold:
            line += (f"; balanced accuracy {100 * signal['balanced_accuracy']:.0f} %, called successful: "
                     f"{100 * signal['true_positive_rate']:.0f} % of successful and "
                     f"{100 * (1 - signal['true_negative_rate']):.0f} % of failed episodes (`{report}`)")  # fmt: skip
        lines.append(line)
    if not lines:
        return []
    return ["", "ACGD's success threshold (the last step's image similarity to the demos at which its curriculum "
            "counts a success) and its own success signal on validation episodes:", "", *lines]  # fmt: skip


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


@dataclass
class RenderTablesConfig:
    scale: str = "cpu"
    results_dir: str = "results"


def render(cfg: RenderTablesConfig) -> None:
    for path in write_tables(cfg.results_dir, cfg.scale):
        print(f"wrote {path}")


def main(argv: list[str] | None = None) -> int:
    """`ucmr-render-tables --scale cpu`: Tables II, III, IV and Fig. 9 from the part JSON (the last stage)."""
    from data_tools import cli

    return cli.run_cli(RenderTablesConfig, render, argv)
