"""The committed Foxglove layouts (viz/foxglove/*.layout.json): generated from the robot specs with foxglove-sdk's panel
configuration classes, well-formed for the app's import, and every topic and message path they use exists in a
recording and its replay's results (no Foxglove install here: this is what can be checked without it)."""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from pipeline import RobotSpec
from pipeline.replay import run_replay
from pipeline.viz.foxglove_layout import foxglove_layout, main

ROOT = Path(__file__).resolve().parents[3]
PANEL_TYPES = {"3D", "Plot", "RosOut", "Tab"}  # the app's panel type ids: 3D, Plot, Log (RosOut), Tabs


def layout_file(robot: str) -> Path:
    return ROOT / "viz" / "foxglove" / f"{robot}.layout.json"


@pytest.mark.parametrize("robot", ["biped", "quadruped"])
def test_committed_layout_is_the_generated_one(robot: str, tmp_path: Path) -> None:
    """``python -m pipeline.viz.foxglove_layout --spec sims/robots/<robot>.json`` writes the committed file byte for
    byte (so its panel settings are foxglove-sdk's, and it is current)."""
    out = tmp_path / "layout.json"
    assert main(["--spec", str(ROOT / "sims" / "robots" / f"{robot}.json"), "-o", str(out)]) == 0
    assert out.read_text() == layout_file(robot).read_text()


def panel_ids(node: Any) -> Iterator[str]:
    """Every panel id of the app's split tree (a panel id, or a split with first and second)."""
    if isinstance(node, str):
        yield node
        return
    assert set(node) == {"first", "second", "direction", "splitPercentage"}, node
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    yield from panel_ids(node["first"])
    yield from panel_ids(node["second"])


@pytest.mark.parametrize("robot", ["biped", "quadruped"])
def test_layout_is_well_formed(robot: str) -> None:
    """The app's layout format: configById of ``<type>!<id>`` panels of the known types, a split tree whose panels
    (and those of each tab) are exactly the configured ones, each used once; plots name their series."""
    layout = json.loads(layout_file(robot).read_text())
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    config = layout["configById"]
    assert {k.split("!")[0] for k in config} <= PANEL_TYPES and all(re.fullmatch(r"\w+!\w+", k) for k in config)
    used = list(panel_ids(layout["layout"]))
    for pid in [p for p in used if p.startswith("Tab!")]:
        for tab in config[pid]["tabs"]:
            assert set(tab) == {"title", "layout"} and tab["title"]
            used += list(panel_ids(tab["layout"]))
    assert sorted(used) == sorted(config)
    assert all(s["label"] and s["value"] for k, c in config.items() if k.startswith("Plot!") for s in c["paths"])


def resolve(message: Any, path: str) -> Any:
    """The value of a Foxglove message path's field part (``.a.b[3].c``) in a decoded message."""
    value = message
    for name, index in re.findall(r"\.(\w+)(?:\[(\d+)\])?", path):
        value = getattr(value, name)
        if index:
            value = value[int(index)]
    return value


def first_messages(*paths: Path) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for path in paths:
        with open(path, "rb") as f:
            for _, channel, _, m in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                out.setdefault(channel.topic, m)
    return out


@pytest.mark.parametrize(("robot", "scenario", "duration"), [("biped", "biped_stand", 0.5),
                                                             ("quadruped", "quadruped_flat", 0.2)])
def test_every_topic_and_path_exists_in_a_log_and_its_results(robot: str, scenario: str, duration: float,
                                                              short_log: Callable[..., Path], tmp_path: Path,
                                                              biped_spec: RobotSpec,
                                                              quadruped_spec: RobotSpec) -> None:
    """Each plot path resolves to a number in a message of its topic, and the 3D panel's and log panels' topics are
    channels of a recording (PD+FF) or of its ``fbid replay --mcap`` results; the layout is the one the robot's spec
    gives (the log's joint order)."""
    log = short_log(scenario, "pdff", duration)
    run_replay(log, mcap=tmp_path / "results.mcap")
    messages = first_messages(log, tmp_path / "results.mcap")
    layout = json.loads(layout_file(robot).read_text())
    spec = biped_spec if robot == "biped" else quadruped_spec
    assert layout == json.loads(json.dumps(foxglove_layout(spec)))
    for pid, cfg in layout["configById"].items():
        if pid.startswith("Plot!"):
            for series in cfg["paths"]:
                topic, field = re.match(r"(/[\w/]+)(\..*)", series["value"]).groups()  # type: ignore[union-attr]
                assert isinstance(resolve(messages[topic], field), float), series["value"]
        elif pid.startswith("RosOut!"):
            assert cfg["topicToRender"] in messages
        elif pid.startswith("3D!"):
            assert set(cfg["topics"]) <= set(messages)
            assert cfg["layers"]["robot"]["topic"] in messages and cfg["followTf"] in {
                tr.child_frame_id for tr in messages["/tf"].transforms}
