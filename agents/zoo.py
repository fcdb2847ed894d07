"""The partner zoo: named human models with their parameters, split into train and test.

A robot trained against a population (``hri-games train-ma --population train``) meets the
``train`` humans; the ``test`` humans are held out for the zero-shot question (how does it do
with humans it never met?), which the ``crossplay`` benchmark suite answers. The members differ
in the parameters the corrective model exposes (arm stiffness ``K_h``, motor noise, integral
action), all in impedance mode, the env's default human action, so one robot policy sees one
action interface. (No passive human: in case 2 its intent moves while it never pulls, so its
cost is the same for every robot and teaches nothing.)
"""

from __future__ import annotations

import copy

__all__ = ["HUMAN_ZOO", "SPLITS", "zoo_members"]

# label -> (registered human name, kwargs); the labels are the crossplay suite's human labels.
HUMAN_ZOO: dict[str, tuple[str, dict]] = {
    "corrective_300": ("corrective", {"stiffness": 300.0}),
    "corrective_800": ("corrective", {"stiffness": 800.0}),
    "corrective_500_noisy": ("corrective", {"stiffness": 500.0, "force_noise_std": 1.0}),
    "corrective_150_noisy": ("corrective", {"stiffness": 150.0, "force_noise_std": 2.0}),
    "corrective_1000": ("corrective", {"stiffness": 1000.0}),
    "corrective_integral": ("corrective", {"stiffness": 400.0, "integral_gain": 200.0}),
}

SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("corrective_300", "corrective_800", "corrective_500_noisy"),
    "test": ("corrective_150_noisy", "corrective_1000", "corrective_integral"),
    "all": tuple(HUMAN_ZOO),
}


def zoo_members(which: str | list | tuple) -> list[dict]:
    """Population members ``{"label", "name", "kwargs", "weight"}`` for a split name
    (``"train"``, ``"test"``, ``"all"``) or a list of zoo labels, equal weights."""
    labels = SPLITS.get(which) if isinstance(which, str) else which
    if labels is None:
        raise ValueError(f"population must be one of {sorted(SPLITS)} or a list of zoo labels, "
                         f"got {which!r}")  # fmt: skip
    if not isinstance(labels, (list, tuple)) or not labels:
        raise ValueError(f"population must be a non-empty list of zoo labels, got {which!r}")
    members = []
    for label in labels:
        if label not in HUMAN_ZOO:
            raise ValueError(
                f"unknown population member {label!r}; valid zoo labels: {sorted(HUMAN_ZOO)}"
            )
        name, kwargs = HUMAN_ZOO[label]
        members.append({"label": label, "name": name, "kwargs": copy.deepcopy(kwargs),
                        "weight": 1.0})  # fmt: skip
    return members
