"""The paper-reproduction report: each claim of Figs. 2-3 (docs/paper_notes.md), as measured.

For every backend and every adaptive variant (the literal law, ``adaptive_optimal``, and the
stabilised one, ``adaptive_robust``), each claim is checked per seed against an explicit
criterion, and reported as holds (every seed), partly (some seeds), fails (none) or n/a (no
data), with the measured value (mean [95% bootstrap CI] over seeds). An episode that diverged,
errored or hit a safety limit fails every claim of its scenario: the claim is about the
behaviour over the whole episode. Criteria (the paper gives none; these are ours, documented):

- C1 case 1, tracking P0 -> P1 -> P2: ``tracking_rms`` < 2 cm and ``final_error`` < 2 cm.
- C2 case 1, stiffness stays near 300 N/m on both axes: min and final within 20 % of 300 N/m.
- C3 case 2, X stiffness drops below 100 N/m while the human pushes: ``stiffness_engaged_min_x``.
- C4 case 2, Y stiffness stays near 300 N/m (a slight drop): ``stiffness_min_y`` >= 240 N/m.
- C5 case 2, X stiffness does not rise after release: final minus at-release X stiffness
  <= 30 N/m (10 % of 300).
- C6 case 2, the robot resumes tracking and reaches P2: ``final_error`` < 2 cm.
- C7 case 2, less force than fixed 300 N/m impedance for the same displacement:
  ``felt_stiffness`` (force per unit of displacement from ``x_d`` while engaged) below the
  impedance robot's on the same seed (common random numbers make the comparison paired).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from hri_games.benchmarks.outcomes import is_ok
from hri_games.benchmarks.tables import (
    MetricSpec,
    bootstrap_rng,
    condition_columns,
    summarize,
)

__all__ = ["CLAIMS", "Claim", "paper_report", "seeds_line"]

K0 = 300.0  # N/m, the paper's initial and comparison stiffness
TOL = 0.02  # m


def _near_300(r: dict) -> bool:
    values = [r.get(f"stiffness_{s}_{a}") for s in ("min", "final") for a in ("x", "y")]
    return all(v is not None and abs(float(v) - K0) <= 0.2 * K0 for v in values)


@dataclass(frozen=True)
class Claim:
    """A claim: scenario, text, the measure shown, the per-seed test (None = paired C7)."""

    key: str
    scenario: str
    text: str
    measure: str
    criterion: str
    test: Callable[[dict], bool] | None


CLAIMS = (
    Claim(
        "C1",
        "case1",
        "robot tracks P0 -> P1 -> P2",
        "tracking_rms",
        "tracking RMS and final error < 2 cm",
        lambda r: r["tracking_rms"] < TOL and r["final_error"] < TOL,
    ),
    Claim(
        "C2",
        "case1",
        "stiffness stays near 300 N/m on both axes",
        "stiffness_min_x",
        "min and final K within 20 % of 300 N/m (X and Y)",
        _near_300,
    ),
    Claim(
        "C3",
        "case2",
        "X stiffness drops below 100 N/m while the human pushes",
        "stiffness_engaged_min_x",
        "min K_x while engaged < 100 N/m",
        lambda r: r["stiffness_engaged_min_x"] < 100.0,
    ),
    Claim(
        "C4",
        "case2",
        "Y stiffness stays near 300 N/m (slight drop)",
        "stiffness_min_y",
        "min K_y >= 240 N/m",
        lambda r: r["stiffness_min_y"] >= 0.8 * K0,
    ),
    Claim(
        "C5",
        "case2",
        "X stiffness does not rise again after release",
        "stiffness_final_x",
        "K_x final - K_x at release <= 30 N/m",
        lambda r: r["stiffness_final_x"] - r["stiffness_release_x"] <= 0.1 * K0,
    ),
    Claim(
        "C6",
        "case2",
        "robot resumes tracking and reaches P2",
        "final_error",
        "final error < 2 cm",
        lambda r: r["final_error"] < TOL,
    ),
    Claim(
        "C7",
        "case2",
        "human needs less force than with fixed 300 N/m impedance",
        "felt_stiffness",
        "felt stiffness below the impedance robot's, same seed",
        None,
    ),
)


def _holds(claim: Claim, record: dict, baseline: dict | None) -> bool | None:
    """Per seed: True/False, or None when the measure does not apply (NaN) or is missing."""
    if not is_ok(record):
        return False
    measure = record.get(claim.measure)
    if not isinstance(measure, int | float) or not math.isfinite(measure):
        return None
    try:
        if claim.test is not None:
            value = claim.test(record)
        elif baseline is None:
            return None
        else:
            value = record["felt_stiffness"] < baseline["felt_stiffness"]
    except (KeyError, TypeError):
        return None
    return bool(value) if not (isinstance(value, float) and math.isnan(value)) else None


def _verdict(results: list[bool | None]) -> str:
    known = [r for r in results if r is not None]
    if not known:
        return "n/a"
    k = sum(known)
    word = "holds" if k == len(known) else ("fails" if k == 0 else "partly")
    return f"{word} ({k}/{len(known)})"


def _value_text(records: list[dict], measure: str, rng) -> str:
    (row,) = summarize(records, [MetricSpec(measure, measure)], by=[], rng=rng)
    if row["n"] == 0:
        return "–"
    if row["n"] == 1:
        return f"{row['mean']:.3g} (n=1)"
    return f"{row['mean']:.3g} [{row['mean_lo']:.3g}, {row['mean_hi']:.3g}]"


def paper_report(
    records: Sequence[dict],
    *,
    command: str,
    variants: Sequence[tuple[str, str]] = (
        ("adaptive_optimal", "literal"),
        ("adaptive_robust", "stabilised"),
    ),
    baseline: str = "stiff",
) -> str:
    """Markdown: claim by claim, per backend and adaptive variant, whether it holds."""
    rng = bootstrap_rng(records)
    backends = list(dict.fromkeys(r["backend"] for r in records))
    lines = [
        "# Paper reproduction: Li et al. (IROS 2015), Figs. 2 and 3",
        "",
        f"{seeds_line(records)} Reproduce: `{command}`",
        "",
        "Verdict per claim: holds (every seed), partly, fails (no seed), n/a (no data); the "
        "value is the measure's mean [95% bootstrap CI] over seeds. An episode that diverged, "
        "errored or hit a safety limit fails every claim. Criteria: "
        "`hri_games.benchmarks.report` docstring.",
    ]
    for backend in backends:
        lines += ["", f"## Backend `{backend}`", ""]
        header = ["claim", "scenario", "criterion", "measure"]
        header += [f"{robot} ({label})" for robot, label in variants]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for claim in CLAIMS:
            row = [f"{claim.key}: {claim.text}", claim.scenario, claim.criterion, claim.measure]
            for robot, _ in variants:
                row.append(_claim_cell(records, claim, backend, robot, baseline, rng))
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", _baseline_line(records, backend, baseline, rng)]
    return "\n".join(lines) + "\n"


_GROUPINGS = ((), ("scenario",), ("scenario", "backend"), ("scenario", "backend", "robot"))


def seeds_line(records: Sequence[dict]) -> str:
    """``"Seeds: 0, 1, 2."``, or per group (``"Seeds: case1: 0; case2: 0, 1, 2."``) at the
    coarsest grouping (scenario, then backend, then robot, then every column that tells cells
    apart) inside which every cell ran the same seeds."""
    if not records:
        return "Seeds: none (no records)."
    identity = [c for c in condition_columns(records) if c != "seed"]
    cells: dict[tuple, set[int]] = {}
    for r in records:
        cells.setdefault(tuple(str(r.get(c)) for c in identity), set()).add(int(r["seed"]))
    for grouping in (*_GROUPINGS, tuple(identity)):
        index = [identity.index(c) for c in grouping if c in identity]
        groups: dict[tuple, set[tuple[int, ...]]] = {}
        for key, seeds in cells.items():
            groups.setdefault(tuple(key[i] for i in index), set()).add(tuple(sorted(seeds)))
        if all(len(seed_sets) == 1 for seed_sets in groups.values()):
            break
    text = {"/".join(g): ", ".join(map(str, next(iter(v)))) for g, v in groups.items()}
    if list(text) == [""]:
        return f"Seeds: {text['']}."
    return "Seeds: " + "; ".join(f"{group}: {seeds}" for group, seeds in text.items()) + "."


def _select(records, backend, robot, scenario):
    return [
        r
        for r in records
        if r["backend"] == backend and r["robot"] == robot and r["scenario"] == scenario
    ]


def _claim_cell(records, claim: Claim, backend: str, robot: str, baseline: str, rng) -> str:
    mine = _select(records, backend, robot, claim.scenario)
    if not mine:
        return "n/a (not run)"
    base = {r["seed"]: r for r in _select(records, backend, baseline, claim.scenario)}
    results = [_holds(claim, r, base.get(r["seed"])) for r in mine]
    value = _value_text(mine, claim.measure, rng)
    if claim.test is None:
        ref = list(base.values())
        value += f" vs {baseline} {_value_text(ref, claim.measure, rng)}" if ref else ""
    return f"{_verdict(results)}: {value}"


def _baseline_line(records, backend: str, baseline: str, rng) -> str:
    parts = []
    for scenario in ("case1", "case2"):
        mine = _select(records, backend, baseline, scenario)
        if mine:
            ok = sum(is_ok(r) for r in mine)
            effort = _value_text(mine, "human_effort", rng) if scenario == "case2" else ""
            parts.append(
                f"{scenario}: {ok}/{len(mine)} episodes completed"
                + (f", human effort {effort} N s" if effort else "")
            )
    if not parts:
        return f"Baseline `{baseline}`: not run on this backend."
    return f"Baseline `{baseline}` (fixed 300 N/m): " + "; ".join(parts) + "."
