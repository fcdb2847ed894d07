"""Fault 5: checkpoint configs are validated on load, errors naming the file and the key.

Each case corrupts a copy of a shipped checkpoint's config the way the issue's probes did; the
untouched copy must load and act like the shipped agent (the control)."""

from __future__ import annotations

import json
import shutil
from importlib import resources

import numpy as np
import pytest

from hri_games.agents.learned import CheckpointError, load, load_shipped


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ckpt")
    root = resources.files("hri_games.agents.checkpoints")
    for suffix in (".zip", ".json"):
        with resources.as_file(root / f"ppo_robot{suffix}") as path:
            shutil.copy(path, folder / f"ppo_robot{suffix}")
    return folder / "ppo_robot"


def _corrupt(stem, tmp_path, change):
    config = json.loads(stem.with_suffix(".json").read_text())
    change(config)
    target = tmp_path / "bad"
    shutil.copy(stem.with_suffix(".zip"), target.with_suffix(".zip"))
    target.with_suffix(".json").write_text(json.dumps(config))  # NaN written as NaN, as json does
    return target


def test_an_intact_copy_loads_and_acts_like_the_shipped_agent(shipped):
    obs = np.array([0.5, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 5.0, 5.0], dtype=np.float32)
    np.testing.assert_array_equal(
        load(shipped).predict(obs)[0], load_shipped("ppo").predict(obs)[0]
    )


def _set(path, value):
    def change(config):
        *head, last = path
        node = config
        for key in head:
            node = node[key]
        if value is KeyError:
            del node[last]
        else:
            node[last] = value

    return change


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (_set(["observation_normalization"], KeyError), "observation_normalization"),
        (
            _set(["observation_normalization", "mean", 3], float("nan")),
            "observation_normalization.mean",
        ),
        (_set(["observation_normalization", "var", 0], -1.0), "observation_normalization.var"),
        (_set(["observation_normalization", "epsilon"], 0.0), "epsilon"),
        (_set(["observation_normalization", "mean"], [0.0] * 3), "observation_normalization.mean"),
        (_set(["algo"], KeyError), "algo"),
        (_set(["algo"], "a2c"), "algo"),
        (_set(["role"], "referee"), "role"),
        (_set(["action_mode"], "impedance"), "action_mode"),
        (_set(["control_dt"], "0.01"), "control_dt"),
        (_set(["action_transform", "low"], 0.0), "action_transform"),
    ],
    ids=[
        "no-stats",
        "nan-mean",
        "negative-var",
        "zero-eps",
        "short-mean",
        "no-algo",
        "algo",
        "role",
        "mode",
        "dt-str",
        "transform",
    ],
)
def test_a_corrupted_config_is_refused_naming_the_file_and_the_key(shipped, tmp_path, change, key):
    bad = _corrupt(shipped, tmp_path, change)
    with pytest.raises(CheckpointError) as caught:
        load(bad)
    assert str(bad.with_suffix(".json")) in str(caught.value) and key in str(caught.value)


def test_unreadable_files_are_refused_naming_the_file(shipped, tmp_path):
    bad = tmp_path / "garbage"
    shutil.copy(shipped.with_suffix(".zip"), bad.with_suffix(".zip"))
    bad.with_suffix(".json").write_bytes(b"\x00\xff not json")
    with pytest.raises(CheckpointError, match=r"garbage\.json: unreadable"):
        load(bad)
    bad.with_suffix(".json").write_text(shipped.with_suffix(".json").read_text())
    bad.with_suffix(".zip").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match=r"garbage\.zip: cannot load"):
        load(bad)
