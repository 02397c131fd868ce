"""Where our Tables II-IV and Fig. 9 order the methods differently from the paper, and why we think they do.

Protocol. Each comparison is one the paper's table makes (a above b in its best-success column); ours
is read from the same runs the table shows: it *holds* when a's mean is above b's, and is called
*within the spread* when the two means are closer than the larger of their two standard deviations
over seeds (at 5 seeds such a gap is no ordering). Every comparison that does not hold is
followed by the reason we give, built from measurements that are committed beside the tables
(the runs' last-iteration diagnostics, `results/reward_landscape_<scale>_water.json`,
`results/scene_probe_<scale>_water.json`, Table III's runs); a reason with no measurement behind it
says so. Nothing here is typed by hand but the prose.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from recipes.policy_results import PAPER_BEST, PAPER_GENERALIZATION

BEST, FINAL = "best_val_success", "final"
SPREAD_NOTE = (
    'Each line is a comparison the paper\'s table makes (its best-success column). "Within the spread": '
    "the two means are closer than the larger standard deviation over seeds, no ordering at 5 seeds."
)


def _values(runs: list[dict], measure: str) -> np.ndarray:
    if measure == FINAL:
        return np.array([r["test"]["success_rate"] for r in runs], float) * 100
    if measure == "new_cups":
        return np.array([np.mean([v["success_rate"] for v in r["test_other_cups"].values()]) for r in runs]) * 100
    return np.array([r[measure] for r in runs], float) * 100


@dataclass
class Comparison:
    name: str  # what the reason is keyed on
    a: str
    b: str
    paper_a: float
    paper_b: float
    ours_a: tuple[float, float]  # mean, std in %
    ours_b: tuple[float, float]
    measure: str = "best"
    kind: str = "above"  # "above": a's mean above b's; "close": a's mean at most the spread below b's
    variant: str | None = None  # the Table II variant both sides run, where they differ only in something else

    @property
    def spread(self) -> float:
        return max(self.ours_a[1], self.ours_b[1])

    @property
    def holds(self) -> bool:
        if self.kind == "close":
            return self.ours_a[0] >= self.ours_b[0] - self.spread
        return self.ours_a[0] > self.ours_b[0]

    @property
    def within_spread(self) -> bool:
        return self.kind == "above" and abs(self.ours_a[0] - self.ours_b[0]) < self.spread

    def line(self) -> str:
        if self.kind == "above" and self.ours_a[0] == self.ours_b[0]:
            verdict = "**tied**"
        else:
            verdict = "holds" if self.holds else "**reversed**" if self.kind == "above" else "**does not hold**"
        if self.within_spread:
            verdict += " (within the spread over seeds)"
        relation = "above" if self.kind == "above" else "close to"
        ours = f"{self.ours_a[0]:.1f} ± {self.ours_a[1]:.1f} vs {self.ours_b[0]:.1f} ± {self.ours_b[1]:.1f}"
        paper = f"paper {self.paper_a} vs {self.paper_b}"
        return f"- {self.a} {relation} {self.b}: {paper}; here {ours} ({self.measure}): {verdict}"


def _compare(name, a, b, runs_a, runs_b, paper_a, paper_b, measure=BEST, variant=None) -> Comparison | None:
    if not runs_a or not runs_b:
        return None
    va, vb = _values(runs_a, measure), _values(runs_b, measure)
    label = "best" if measure == BEST else ("final, new cups vs training cup" if measure == "new_cups" else measure)
    return Comparison(name, a, b, paper_a, paper_b, (va.mean(), va.std()), (vb.mean(), vb.std()), label,
                      variant=variant)  # fmt: skip


def landscape_path(results_dir: str | Path, scale: str, name: str = "water") -> Path:
    """Where `recipes.reward_landscape` writes its report on `name` (a task, or a task and its setting such as
    `quantitative_50`, or a task and the encoder it was measured on such as `water_generic`)."""
    return Path(results_dir) / f"reward_landscape_{scale}_{name}.json"


def _read(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.exists() else None


def _largest_swing(runs: list[dict]) -> float:
    """Mean over runs of the largest change of validation success between consecutive evaluations (%)."""
    swings = [max(abs(b["success_rate"] - a["success_rate"]) for a, b in zip(h, h[1:]))
              for h in (r["history"] for r in runs) if len(h) > 1]  # fmt: skip
    return 100 * float(np.mean(swings)) if swings else float("nan")


def _diagnostic(runs: list[dict], key: str) -> float | None:
    got = [r["last_iteration"][key] for r in runs if key in r.get("last_iteration", {})]
    return float(np.mean(got)) if got else None


def _gap_widened(c: Comparison) -> bool:
    """a's lead over b is more than twice the paper's, as a ratio (an ordering that holds, by far more)."""
    return c.ours_a[0] > 2 * (c.paper_a / max(c.paper_b, 1e-9)) * max(c.ours_b[0], 1.0)


METHOD_PREFIXES = {"ours": "", "ACGD": "acgd_", "GAIfO": "gaifo_"}  # a method's Table II variants: <prefix>self_bc ...


def table2_comparisons(runs: dict[str, dict[str, list[dict]]]) -> list[Comparison]:
    """`runs`: encoder row -> variant -> runs, as Table II reads them."""
    u, g = runs.get("ucmr", {}), runs.get("generic", {})
    p = PAPER_BEST
    out = [
        _compare("self_bc", "ours with Self-BC", "ours without", u.get("self_bc"), u.get("no_self_bc"),
                 p["self_bc"], p["no_self_bc"]),
        _compare("self_bc", "ACGD with Self-BC", "ACGD without", u.get("acgd_self_bc"), u.get("acgd_no_self_bc"),
                 p["acgd_self_bc"], p["acgd_no_self_bc"]),
        _compare("self_bc", "GAIfO with Self-BC", "GAIfO without", u.get("gaifo_self_bc"), u.get("gaifo_no_self_bc"),
                 p["gaifo_self_bc"], p["gaifo_no_self_bc"]),
    ]  # fmt: skip
    for suffix, words in (("self_bc", "with Self-BC"), ("no_self_bc", "without Self-BC")):
        ours, acgd, gaifo = u.get(suffix), u.get(f"acgd_{suffix}"), u.get(f"gaifo_{suffix}")
        out += [
            _compare("acgd", f"ours {words}", f"ACGD {words}", ours, acgd, p[suffix], p[f"acgd_{suffix}"]),
            _compare("gaifo", f"ACGD {words}", f"GAIfO {words}", acgd, gaifo, p[f"acgd_{suffix}"],
                     p[f"gaifo_{suffix}"]),
        ]  # fmt: skip
        for method, prefix in METHOD_PREFIXES.items():
            variant = f"{prefix}{suffix}"
            out.append(_compare("generic", f"UCMR encoder, {method} {words}", f"ResNet50 stand-in, {method} {words}",
                                u.get(variant), g.get(variant), p[variant], 0.0, variant=variant))  # fmt: skip
    ours = u.get("self_bc")
    if ours and all("test_other_cups" in r for r in ours):
        new, train = _values(ours, "new_cups"), _values(ours, FINAL)
        # the paper's claim: new cups cost little (its best on them is 1 point below the training cup's)
        out.append(Comparison("cups", "the two new cups (ours with Self-BC)", "the training cup",
                              PAPER_GENERALIZATION["self_bc"], p["self_bc"], (new.mean(), new.std()),
                              (train.mean(), train.std()), "ours final, paper best", kind="close"))  # fmt: skip
    return [c for c in out if c is not None]


def table2_reasons(runs, comparisons: list[Comparison], results_dir: str, scale: str, table3: dict) -> list[str]:
    """One paragraph per kind of comparison that does not hold."""
    u = runs.get("ucmr", {})
    failed = {c.name for c in comparisons if not c.holds}
    out = []
    if "self_bc" in failed:
        all_runs = [r for v in ("self_bc", "no_self_bc", "acgd_self_bc", "acgd_no_self_bc") for r in u.get(v, [])]
        finals = {v: _values(u[v], FINAL).mean() for v in ("self_bc", "no_self_bc") if u.get(v)}
        final = (f" On the final policy ours with Self-BC scores {finals['self_bc']:.1f} % and without "
                 f"{finals['no_self_bc']:.1f} %." if len(finals) == 2 else "")  # fmt: skip
        out.append("*Self-BC.* The best-success column is the maximum over a run's validations, and a run's "
                   f"validation success moves by {_largest_swing(all_runs):.0f} points between consecutive "
                   "evaluations (largest move, mean over the runs with and without Self-BC), so five maxima "
                   f"order these variants poorly.{final}")  # fmt: skip
    if "gaifo" in failed or any(c.name == "gaifo" and c.ours_b[0] == 0 for c in comparisons):
        gaifo = [r for v in ("gaifo_self_bc", "gaifo_no_self_bc") for r in u.get(v, [])]
        expert, agent = _diagnostic(gaifo, "disc_expert_acc"), _diagnostic(gaifo, "disc_agent_acc")
        reward = _diagnostic(gaifo, "reward_mean")
        if expert is not None and agent is not None and reward is not None:
            out.append(f"*GAIfO.* At the last iteration its discriminator classifies {100 * expert:.0f} % of the "
                       f"expert pairs and {100 * agent:.0f} % of the agent's correctly and the reward averages "
                       f"{reward:.4f} per step: it tells the agent from the demos completely, so −log(1 − D) is "
                       "close to 0 for everything the agent does and PPO has nothing to climb. The paper's "
                       "discriminator (real images, its own training schedule) kept some signal; we did not "
                       "weaken ours to match.")  # fmt: skip
    if "acgd" in failed or any(c.name == "acgd" and _gap_widened(c) for c in comparisons):
        landscape = _read(landscape_path(results_dir, scale))
        image = table3.get("image_reward_self_bc")
        text = "*ACGD.* ACGD's reward is Eq. 4's image term alone, so the reward does not explain its gap to ours"
        if image:
            text += (
                f": ours with that same image-only reward reaches {_values(image, BEST).mean():.1f} % best (Table III)"
            )
        text += ". What ACGD adds is its curriculum, and the curriculum judges success by ACGD's own reward."
        if landscape and "own_success_signal" in landscape:
            s = landscape["own_success_signal"]
            text += (f" On validation episodes that signal calls {100 * (1 - s['true_negative_rate']):.0f} % of the "
                     f"failed episodes successful (balanced accuracy {100 * s['balanced_accuracy']:.0f} % at its "
                     f"threshold; `{landscape_path(results_dir, scale)}`): the curriculum counts episodes "
                     "that did not pour as successes and raises the difficulty on them.")  # fmt: skip
        out.append(
            text + " The paper does not say what success signal its ACGD read; a signal from the "
            "simulator's truth would give ACGD information our method never sees, so we keep its own."
        )
    generic_failed = [c for c in comparisons if c.name == "generic" and not c.holds]
    if any(c.ours_a[0] > 0 for c in generic_failed):
        probe = _read(Path(results_dir) / f"scene_probe_{scale}_water.json")
        text = ("*ResNet50.* The paper's ResNet50 is ImageNet-pretrained and scores 0 %; ours is an offline stand-in "
                "trained on this env's own frames (SimSiam, no audio labels), so it has seen the scenes the policy "
                "acts in.")  # fmt: skip
        if probe:
            enc = probe["scenes"]["default"]["encoders"].get("ResNet50 (random init)", {})
            if "probe_heldout_acc_unmixed" in enc:
                text += (" And the default scene is easy to read: a linear probe on *random* ResNet50 features tells "
                         f"the audio class {100 * enc['probe_heldout_acc_unmixed']:.0f} % of the time "
                         f"(`results/scene_probe_{scale}_water.json`).")  # fmt: skip
        out.append(text)
    out += _fails_on_both_encoders(runs, generic_failed)
    if "cups" in failed:
        probe = _read(Path(results_dir) / f"scene_probe_{scale}_water.json")
        text = "*New cups.* " + cup_outcomes(u.get("self_bc", []))
        text += ("The UCMR encoder at this scale was trained on episodes with the white cup only, and the cups differ "
                 "in shape as well as look: which of the two the policy fails on we have not separated;")  # fmt: skip
        if probe:
            d, v = (probe["scenes"][k]["encoders"]["UCMR"]["probe_heldout_acc_unmixed"]
                    for k in ("default", "varied (--scene train)"))  # fmt: skip
            text += (f" the nearest measurement, its audio-class probe, falls from {100 * d:.0f} % on the default "
                     f"scene to {100 * v:.0f} % on scenes it did not see (`results/scene_probe_{scale}_water.json`),"
                     " and the reward sees through the same encoder.")  # fmt: skip
        else:
            text += " the scene probe that would be the nearest measurement is not committed."
        out.append(text)
    out += self_bc_never_trained(runs)
    out += simple_cnn_note(runs)
    return out


def _fails_on_both_encoders(runs, generic_failed: list[Comparison]) -> list[str]:
    """For a UCMR-above-stand-in comparison lost because the method scores 0 on UCMR's features: the
    stand-in's few points are not a better encoder but the method failing on both (the paper's row is 0)."""
    g = runs.get("generic", {})
    lost = {c.variant for c in generic_failed if c.ours_a[0] == 0}
    lines = []
    for method, prefix in METHOD_PREFIXES.items():
        cells = []
        for suffix, words in (("self_bc", "with Self-BC"), ("no_self_bc", "without Self-BC")):
            if f"{prefix}{suffix}" in lost:
                v = g.get(f"{prefix}{suffix}") or []
                cells.append(f"{words} {_values(v, BEST).mean():.1f} % best, {_values(v, FINAL).mean():.1f} % final")
        if not cells:
            continue
        lines.append(f"*{method} on the ResNet50 stand-in.* {method} scores 0 % on UCMR's features, so the stand-in's "
                     f"few points ({'; '.join(cells)}; the best is the maximum over a run's validations) "
                     f"out-score it: {method} fails on both encoders, as the paper's ResNet50 row does.")  # fmt: skip
    return lines


def same_runs(runs_a: list[dict] | None, runs_b: list[dict] | None) -> bool:
    """Whether two variants' runs are the same to the last digit: each seed's test outcome, validation
    history and last-iteration diagnostics equal. With and without Self-BC from the same seeds, that means Self-BC
    never trained (a cloning step changes the actor)."""
    if not runs_a or not runs_b:
        return False

    def key(runs: list[dict]) -> list[tuple]:
        return [(r.get("seed"), r["test"], r.get("last_iteration"), r.get("best_val_success"), r.get("history"))
                for r in runs]  # fmt: skip

    return key(runs_a) == key(runs_b)


SELF_BC_PAIRS = {method: (f"{prefix}self_bc", f"{prefix}no_self_bc") for method, prefix in METHOD_PREFIXES.items()}
ROW_WORDS = {"ucmr": "UCMR", "generic": "the ResNet50 stand-in", "simple_cnn": "the simple CNN"}


def self_bc_never_trained(runs) -> list[str]:
    """Where a method's runs with Self-BC equal those without, its two columns are one experiment: say so,
    with the pool it ended at (nothing empties the pool but a cloning step, so that is its largest)."""
    found = []
    for row, by_variant in runs.items():
        for method, (with_bc, without) in SELF_BC_PAIRS.items():
            if same_runs(by_variant.get(with_bc), by_variant.get(without)):
                pools = [r["last_iteration"]["pool_size"] for r in by_variant[with_bc]
                         if "pool_size" in r.get("last_iteration", {})]  # fmt: skip
                held = f" (it ended at {min(pools):.0f}–{max(pools):.0f} pairs)" if pools else ""
                found.append(f"{method} on {ROW_WORDS.get(row, row)}{held}")
    if not found:
        return []
    return ["*Self-BC that never trained.* With and without Self-BC these runs are the same to the last digit "
            "(each seed's test outcome, validations and last-iteration diagnostics): " + "; ".join(found)
            + ". Self-BC waits for a pool of above-average steps (`self_bc.min_pool`, §4.1.3) that their reward "
            "never filled, so their two columns are one experiment, not an ablation."]  # fmt: skip


def cup_outcomes(runs: list[dict]) -> str:
    """What the final policies did in each cup (test seeds, mean over runs), with each cup's size: where the
    water went is what tells a missed pour (little in the cup) from an overfilled or spilt one."""
    from ucmr_policy.constants import DEFAULT_CUP
    from ucmr_policy.envs.specs import CUPS

    outcomes = {DEFAULT_CUP: [r["test"] for r in runs]}
    for name in sorted({c for r in runs for c in r.get("test_other_cups", {})}):
        outcomes[name] = [r["test_other_cups"][name] for r in runs if name in r.get("test_other_cups", {})]
    parts = []
    for name, tests in outcomes.items():
        cup = CUPS.get(name)
        size = f", r {100 * cup.radius_m:.1f} × h {100 * cup.height_m:.1f} cm" if cup else ""
        mean = {k: np.mean([t[k] for t in tests]) for k in ("success_rate", "in_target_ml", "spilled_ml")}
        label = f"{name} (training)" if name == DEFAULT_CUP else name
        parts.append(f"{label}{size}: {100 * mean['success_rate']:.0f} % success, {mean['in_target_ml']:.0f} ml in "
                     f"the cup, {mean['spilled_ml']:.0f} ml spilled")  # fmt: skip
    return "Ours with Self-BC, final policies on the test seeds, mean over the runs: " + "; ".join(parts) + ". "


def simple_cnn_note(runs) -> list[str]:
    """The end-to-end CNN is not in the paper's table, so it has no ordering to differ from; for each method
    whose every run on it fails, say what the runs did (the test outcome, and whether it is the same for all
    seeds)."""
    cnn_runs = runs.get("simple_cnn", {})
    sentences = []
    for method, prefix in METHOD_PREFIXES.items():
        cnn = [r for suffix in ("self_bc", "no_self_bc") for r in cnn_runs.get(f"{prefix}{suffix}", [])]
        if not cnn or _values(cnn, BEST).max() > 0:
            continue
        poured = np.array([r["test"]["in_target_ml"] for r in cnn])
        spilled = np.array([r["test"]["spilled_ml"] for r in cnn])
        text = (
            f"{'Ours' if method == 'ours' else method}: none of its {len(cnn)} runs ever succeeds; on "
            f"the test seeds they put {poured.mean():.0f} ml in the cup and spill {spilled.mean():.0f} ml on average"
        )
        if poured.std() < 0.1 and spilled.std() < 0.1:
            text += ", the same to a tenth of a millilitre for every training seed"
        if poured.max() < 1 and spilled.max() < 1:
            text += ": they never pour"
        elif spilled.mean() > poured.mean() / 10:
            text += ": they pour on past the point the demos stop"
        sentences.append(text + ".")
    if not sentences:
        return []
    return [
        "*Simple CNN.* " + " ".join(sentences) + " Trained from scratch by the RL and Self-BC losses alone, the CNN "
        "has not learned the task at this scale; UCMR's frozen features give the actor a reading of the scene from "
        "the start."
    ]


def _heading(comparisons: list[Comparison]) -> list[str]:
    return ["", "## Against the paper's ordering", "", SPREAD_NOTE, "", *[c.line() for c in comparisons]]


def _why(reasons: list[str]) -> list[str]:
    """The reasons, one paragraph each (nothing when there are none)."""
    if not reasons:
        return []
    paragraphs = [line for reason in reasons for line in (reason, "")][:-1]
    return ["", "Why we think it differs (our reading of the measurements named):", "", *paragraphs]


def table2_section(runs, results_dir: str, scale: str, table3: dict) -> list[str]:
    comparisons = table2_comparisons(runs)
    if not comparisons:
        return []
    return _heading(comparisons) + _why(table2_reasons(runs, comparisons, results_dir, scale, table3))


def table3_section(
    ours: list[dict] | None, single: dict, results_dir: str = "results", scale: str = "cpu"
) -> list[str]:
    p = PAPER_BEST
    comparisons = [
        _compare("image", "multimodal", "image only", ours, single.get("image_reward_self_bc"), p["self_bc"],
                 p["image_reward_self_bc"]),
        _compare("audio", "multimodal", "audio only", ours, single.get("audio_reward_self_bc"), p["self_bc"],
                 p["audio_reward_self_bc"]),
    ]  # fmt: skip
    comparisons = [c for c in comparisons if c is not None]
    if not comparisons:
        return []
    lines = _heading(comparisons)
    lines += _image_only_reason(comparisons, ours, single.get("image_reward_self_bc"), results_dir, scale)
    audio = single.get("audio_reward_self_bc")
    if audio and _values(audio, BEST).mean() < p["audio_reward_self_bc"] / 2:
        path = landscape_path(results_dir, scale)
        variants = (_read(path) or {}).get("variants")
        if variants and all(v in variants for v in ("multimodal", "image", "audio")):
            a, i, m = (variants[v] for v in ("audio", "image", "multimodal"))
            weaker_rank = (a["auc"] or 0) < (i["auc"] or 0) - 0.1
            weaker_top = a["successes_among_top_10"] <= i["successes_among_top_10"] - 3
            if weaker_rank or weaker_top:
                verdict = (f"RL climbs to the top of its reward, and there audio alone pays "
                           f"{10 - a['successes_among_top_10']} failed episodes among its 10 best-paid, so it is "
                           "a weaker guide than the image term; whether that accounts for all of the shortfall we "
                           "have not measured")  # fmt: skip
            else:
                verdict = ("the audio term ranks episodes about as well as the image term, so that is not the "
                           "reason; we have not found it")  # fmt: skip
            lines += ["", f"The audio-only reward falls far below the paper's single-modal figure. On the reward "
                      f"landscape's validation episodes (`{path}`) the audio term alone ranks a successful episode "
                      f"above a failed one with AUC {a['auc']} (image alone {i['auc']}, the configured multimodal "
                      f"reward {m['auc']}) and pays {a['successes_among_top_10']} successes among its 10 best-paid "
                      f"episodes (image {i['successes_among_top_10']}, multimodal "
                      f"{m['successes_among_top_10']}): {verdict}."]  # fmt: skip
        else:
            lines += ["", "The audio-only reward falls far below the paper's single-modal figure. We have not "
                      "measured why; the measurement that would tell is the audio term's own separation of "
                      "successful from failed episodes (`recipes.reward_landscape`'s `variants`)."]  # fmt: skip
    return lines


def _image_only_reason(comparisons: list[Comparison], ours, image, results_dir: str, scale: str) -> list[str]:
    """When multimodal does not beat image only: whether the audio term adds separation of successful from
    failed episodes that the image term lacks (the reward landscape's `variants`), and how noisy the best
    column is."""
    if all(c.holds for c in comparisons if c.name == "image"):
        return []
    swing = _largest_swing([*ours, *image])
    noise = (f" The best column is the maximum over a run's validations, which move by {swing:.0f} points between "
             "consecutive evaluations (largest move, mean over both variants' runs).")  # fmt: skip
    path = landscape_path(results_dir, scale)
    variants = (_read(path) or {}).get("variants")
    if not variants or not all(v in variants for v in ("multimodal", "image")):
        return ["", "Multimodal does not beat image only here. We have not measured why; the measurement that would "
                "tell is whether the audio term adds to the image term's separation of successful from failed "
                f"episodes (`recipes.reward_landscape`'s `variants`).{noise}"]  # fmt: skip
    m, i = variants["multimodal"], variants["image"]
    if (i["auc"] or 0) >= (m["auc"] or 0) - 0.02 and i["successes_among_top_10"] >= m["successes_among_top_10"] - 1:
        verdict = ("the audio term adds no separation the image term lacks, so adding it gives the policy no "
                   "better guide")  # fmt: skip
    else:
        verdict = "the multimodal reward is the better guide, so the reward's separation does not explain it"
    return ["", f"Multimodal does not beat image only here. On the reward landscape's validation episodes (`{path}`) "
            f"the image term alone ranks a successful episode above a failed one with AUC {i['auc']} and pays "
            f"{i['successes_among_top_10']} successes among its 10 best-paid episodes; the configured multimodal "
            f"reward has AUC {m['auc']} and {m['successes_among_top_10']}: {verdict}.{noise}"]  # fmt: skip


def unsolvable_reason(task: str, results_dir: str, scale: str, variant: str | None = None) -> list[str]:
    """When the discrete actions cannot solve `task` from every start tried (`recipes.solvability`), no method
    can succeed more often than from the starts that can be solved: say so. `variant` names a setting of the
    task such as a quantitative target, searched on its own (`solvability_<scale>_<task>_<variant>.json`)."""
    from recipes.reward_landscape import target_label

    file_name = f"solvability_{scale}_{task}_{variant}.json" if variant else f"solvability_{scale}.json"
    report = _read(Path(results_dir) / file_name)
    if not report or task not in report["tasks"]:
        return []
    searches = report["tasks"][task]["searches"]
    label = target_label({"task": task, "target_ml": report["tasks"][task].get("target_ml")})
    found = sum(s["success"] is not None for s in searches)
    if found == len(searches):
        return []
    solved = "; ".join(f"for {name} they find one from {sum(s['success'] is not None for s in t['searches'])} of "
                       f"{len(t['searches'])}" for name, t in report["tasks"].items() if name != task)  # fmt: skip
    searched = (f"*The task.* A beam search over the env's discrete macro actions (width {report['width']}) and "
                "the open-loop tilt / hold sequences, with the simulator's truth "
                f"(`results/{file_name}`), ")  # fmt: skip
    if found:
        from ucmr_policy.envs.pouring_env import PouringConfig

        jitter_cm = 100 * PouringConfig().start_jitter_m
        return [searched + f"find a successful {task} pour{label} from only {found} of the {len(searches)} episode "
                f"starts they tried{'; ' + solved if solved else ''}. From the others none was found (the starts "
                f"differ only in their jitter of up to {jitter_cm:g} cm), so no method may succeed from every "
                "start."]  # fmt: skip
    clean = max(s["most_in_cup_within_spill_tolerance"]["in_target_ml"] for s in searches)
    return [searched + f"find no successful {task} pour{label} from any of the "
            f"{len(searches)} episode starts they tried, and at most {clean:.0f} ml in the cup while no more than the "
            f"spill tolerance was on the table{'; ' + solved if solved else ''}. No method can succeed at "
            f"{task}{label} in this env's discrete mode as it stands, so this row compares nothing: the material "
            "needs another discrete-mode start (`PouringConfig.macro_start`, see `recipes.start_sweep`)."]  # fmt: skip


def search_reason(task: str, results_dir: str, scale: str, variant: str | None = None) -> list[str]:
    """Whether trained policies that fail sit on a maximum of the reward or below a better-paid success
    (`recipes.reward_landscape --policies`, on `task`; `variant` names a setting of it such as a
    quantitative target, `reward_landscape_<scale>_<task>_<variant>.json`): the reward's fault or the
    search's."""
    name = f"{task}_{variant}" if variant else task
    path = landscape_path(results_dir, scale, name)
    landscape = _read(path) or {}
    trained, multimodal = landscape.get("trained_policies"), (landscape.get("variants") or {}).get("multimodal")
    if not trained or not multimodal or any(r["best_success_reward"] is None for r in trained):
        return []
    best = trained[0]["best_success_reward"]
    below = all(r["mean_reward"] < best for r in trained)
    runs = ", ".join(f"`{r['run']}` {r['successes']} ({r['mean_reward']:.2f})" for r in trained)
    verdict = ("they stop below a better-paid pour they did not find: the search falls short, not the reward"
               if below else "some earn as much as the best-paid success: the reward pays what they do")  # fmt: skip
    from recipes.reward_landscape import target_label

    n_searched = sum(e["success"] for e in landscape.get("searched") or [])
    searched = f" (with the beam search's {n_searched} successes, from its own starts)" if n_searched else ""
    heading = "*The search.*" if below else "*The reward.*"
    return [f"{heading} On the reward landscape's validation episodes of {task}{target_label(landscape)}{searched} "
            f"(`{path}`) "
            f"the configured reward ranks a successful pour above a failed one with AUC {multimodal['auc']}"
            f"{' (below chance: it pays failures more)' if multimodal['auc'] < 0.5 else ''} and pays "
            f"{multimodal['successes_among_top_10']} successes among its 10 best-paid episodes. Trained greedy "
            f"policies, successes and mean reward per episode under that reward: {runs}; the best-paid success "
            f"earns {best:.2f}: {verdict}."]  # fmt: skip


def pairs_section(
    pairs: list[tuple[str, str, list[dict] | None, list[dict] | None, float, float]], reasons: list[str] | None = None
) -> list[str]:
    """The ordering section of a table whose comparisons are plain pairs (Table IV, Fig. 9): (a, b, a's runs,
    b's runs, paper a, paper b). A comparison that does not hold gets `reasons` (measured) or, without any,
    a line saying it is not explained yet."""
    comparisons = [c for c in (_compare(a, a, b, ra, rb, pa, pb) for a, b, ra, rb, pa, pb in pairs) if c]
    if not comparisons:
        return []
    lines = _heading(comparisons)
    failed = [c for c in comparisons if not c.holds]
    if failed and reasons:
        lines += _why(reasons)
    elif failed:
        lines += ["", f"Why {'these differ' if len(failed) > 1 else 'this differs'}: not measured on this task. "
                  "Table II's reasons were measured on water; whether they carry over here is untested."]  # fmt: skip
    return lines
