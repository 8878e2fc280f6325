"""A Foxglove layout for a robot's fbid logs: the robot in 3D with its foot-force arrows, plots of torques and forces,
and the event logs; open it with the log (and the replay's ``--mcap`` results) in Foxglove.

Panels (the left column, and tabs on the right)::

    3D          the URDF from /robot_description placed by /tf and /tf_static, following the base link; the arrows of
                /fbid/wrench_markers/truth and /pred (the log) and /fbid/replay/wrench_markers/momentum (the replay)
    Log         tabs: /rosout (the log's events) and /fbid/replay/rosout (the replay's jump events and summary)
    torques     one plot per joint of the first foot's leg: tau (/joint_states effort, applied), tau_ff
                (/joint_states/desired effort), tau_id (/fbid/replay/joint_states/tau_id, eq 15)
    forces      per foot, the normal force (z of its wrench frame) of every source: truth, pred (the log), momentum
                (the default estimator), eq6 (the replay), and the tangential x, y of truth and momentum

The file format is the one the Foxglove app exports and imports ("Import from file...": ``configById`` with panel
ids ``<type>!<id>`` and a ``layout`` tree of splits); each panel's configuration is built with the panel
configuration classes of ``foxglove-sdk`` (``foxglove.layouts``), the vendor's own schema of those settings.
``python -m pipeline.viz.foxglove_layout --spec ROBOT.json -o OUT.json`` writes it for a robot spec (the
committed ``viz/foxglove/*.layout.json`` are the two bundled robots'); ``... --log LOG.mcap`` for a log's robot.
"""

from __future__ import annotations

import argparse
import json
import sys
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import FbidError, ModelError
from ..io.schema import REPLAY_NAMESPACE, Topic, wrench_markers_topic, wrench_topic
from ..replay.config import DEFAULT_FORCE_ESTIMATORS
from ..robot.spec import RobotSpec
from ..robot.wrench import wrench_frames

__all__ = ["LOG_SOURCES", "REPLAY_SOURCES", "foxglove_layout", "leg_joints", "main"]

LOG_SOURCES = ("truth", "pred")  # the recorder's wrench sources
EST = DEFAULT_FORCE_ESTIMATORS[0]  # the replay's default estimate (the summary's "est")
REPLAY_SOURCES = (EST, "eq6")  # the replay's, shown beside them (its truth and pred repeat the log's)
_COLORS = {"truth": "#5a5a5a", "pred": "#1f77b4", EST: "#d62728", "eq6": "#9467bd", "tau": "#2ca02c",
           "tau_ff": "#ff7f0e", "tau_id": "#1f77b4"}
TAU_ID_TOPIC = f"{REPLAY_NAMESPACE}/joint_states/tau_id"


def _sdk() -> Any:
    try:
        import foxglove.layouts as fl
    except ImportError as err:
        raise FbidError("writing a Foxglove layout needs foxglove-sdk (pip install 'fbid[dev]')") from err
    return fl


def leg_joints(urdf_xml: str, foot_link: str) -> list[str]:
    """The movable joints from the root link to ``foot_link``, root first (a leg, for the torque plots)."""
    root = ET.fromstring(urdf_xml)
    parent_joint = {j.find("child").get("link"): j for j in root.iter("joint")}  # type: ignore[union-attr]
    chain, link = [], foot_link
    while link in parent_joint:
        joint = parent_joint[link]
        if joint.get("type") != "fixed":
            chain.append(str(joint.get("name")))
        link = str(joint.find("parent").get("link"))  # type: ignore[union-attr]
    return chain[::-1]


def _root_link(urdf_xml: str) -> str:
    root = ET.fromstring(urdf_xml)
    children = {j.find("child").get("link") for j in root.iter("joint")}  # type: ignore[union-attr]
    roots = [str(link.get("name")) for link in root.iter("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise ModelError(f"URDF must have exactly one root link, found {roots}")
    return roots[0]


def _config(fl: Any, panel: Any) -> dict[str, Any]:
    """A panel's configuration as the JSON the SDK writes for it."""
    return dict(json.loads(fl.Layout(content=panel).to_json())["content"]["config"])


def _series(fl: Any, path: str, label: str, color: str) -> Any:
    return fl.PlotSeries(value=path, label=label, color=color, enabled=True, timestamp_method="receiveTime")


def _plot(fl: Any, series: list[Any]) -> dict[str, Any]:
    cfg = fl.PlotConfig(paths=series, show_legend=True, legend_display="floating", is_synced=True,
                        x_axis_val="timestamp", show_x_axis_labels=True, show_y_axis_labels=True)
    return _config(fl, fl.PlotPanel(config=cfg))


def _three_d(fl: Any, spec: RobotSpec, base: str) -> dict[str, Any]:
    height = spec.nominal_base_height_m if spec.nominal_base_height_m > 0 else 0.5
    markers = [wrench_markers_topic(s) for s in LOG_SOURCES] + [
        wrench_markers_topic(s, REPLAY_NAMESPACE) for s in REPLAY_SOURCES]
    cfg = fl.ThreeDeeConfig(
        follow_tf=base,
        follow_mode="follow-position",
        camera_state=fl.ThreeDeeCameraState(distance=4 * height, perspective=True, phi=65, theta_offset=45,
                                            target=[0, 0, 0], target_offset=[0, 0, 0],
                                            target_orientation=[0, 0, 0, 1], fovy=45, near=0.01, far=5000),
        scene=fl.BaseRendererSceneSettings(transforms=fl.BaseRendererTransforms(show_label=False,
                                                                                 enable_preloading=True)),
        layers={
            "grid": fl.BaseRendererGridLayerSettings(instance_id="grid", label="Grid", visible=True, frame_id="world",
                                                     size=10 * height, divisions=20, line_width=1, color="#248eff",
                                                     position=[0, 0, 0], rotation=[0, 0, 0], order=1),
            "robot": fl.BaseRendererUrdfLayerSettings(instance_id="robot", label=spec.name, visible=True,
                                                      source_type="topic", topic=str(Topic.ROBOT_DESCRIPTION),
                                                      display_mode="visual", fallback_color="#c8c8c8", order=2),
        },
        topics={t: fl.BaseRendererRosMarkerTopicSettings(visible=True) for t in markers},
    )
    return _config(fl, fl.ThreeDeePanel(config=cfg))


def _log(fl: Any, topic: str) -> dict[str, Any]:
    cfg = fl.LogConfig(topic_to_render=topic, search_terms=[], show_level=True, show_name=True, show_time=True)
    return _config(fl, fl.LogPanel(config=cfg))


def _mosaic(ids: Sequence[str], direction: str, shares: Sequence[float] | None = None) -> Any:
    """The app's split tree of panels ``ids`` side by side (``row``) or stacked (``column``)."""
    shares = list(shares) if shares is not None else [1.0] * len(ids)
    if len(ids) == 1:
        return ids[0]
    first = shares[0] / sum(shares)
    return {"first": ids[0], "second": _mosaic(ids[1:], direction, shares[1:]), "direction": direction,
            "splitPercentage": round(100 * first, 3)}


def foxglove_layout(spec: RobotSpec, joint_names: Sequence[str] | None = None) -> dict[str, Any]:
    """The layout of a robot's logs (see the module docstring); ``joint_names``: the order of ``/joint_states``
    (default: the URDF's movable joints, Pinocchio's order: the spec's model)."""
    fl = _sdk()
    joints = list(joint_names) if joint_names is not None else list(spec.model().joint_names)
    base = _root_link(spec.urdf_xml)
    frames = wrench_frames(spec)
    feet = list(spec.feet)
    leg = leg_joints(spec.urdf_xml, frames[feet[0]].link)
    config: dict[str, Any] = {"3D!robot": _three_d(fl, spec, base), "RosOut!events": _log(fl, str(Topic.ROSOUT)),
                              "RosOut!replay": _log(fl, f"{REPLAY_NAMESPACE}/rosout")}
    torque_ids = []
    for joint in leg:
        i = joints.index(joint)
        pid = f"Plot!tau_{joint}"
        torque_ids.append(pid)
        config[pid] = _plot(fl, [
            _series(fl, f"{Topic.JOINT_STATES}.effort[{i}]", f"{joint} tau (applied, N m)", _COLORS["tau"]),
            _series(fl, f"{Topic.JOINT_STATES_DESIRED}.effort[{i}]", f"{joint} tau_ff (logged)", _COLORS["tau_ff"]),
            _series(fl, f"{TAU_ID_TOPIC}.effort[{i}]", f"{joint} tau_id (replay, eq 15)", _COLORS["tau_id"]),
        ])
    force_ids = []
    for foot in feet:
        topics = {s: wrench_topic(s, foot) for s in LOG_SOURCES} | {
            s: wrench_topic(s, foot, REPLAY_NAMESPACE) for s in REPLAY_SOURCES}
        config[f"Plot!fz_{foot}"] = _plot(fl, [
            _series(fl, f"{t}.wrench.force.z", f"{foot} normal force {s} (N)", _COLORS[s]) for s, t in topics.items()])
        config[f"Plot!fxy_{foot}"] = _plot(fl, [
            _series(fl, f"{topics[s]}.wrench.force.{a}", f"{foot} f{a} {s} (N)", _COLORS[s] if a == "x" else
                    _COLORS[s] + "99") for s in ("truth", EST) for a in ("x", "y")])
        force_ids += [f"Plot!fz_{foot}", f"Plot!fxy_{foot}"]
    config["Tab!logs"] = {"activeTabIdx": 0, "tabs": [{"title": "events (log)", "layout": "RosOut!events"},
                                                      {"title": "replay", "layout": "RosOut!replay"}]}
    config["Tab!plots"] = {"activeTabIdx": 0, "tabs": [
        {"title": f"torques ({feet[0]} leg)", "layout": _mosaic(torque_ids, "column")},
        {"title": "foot forces", "layout": _mosaic(force_ids, "column")}]}
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _mosaic([_mosaic(["3D!robot", "Tab!logs"], "column", [3, 1]), "Tab!plots"], "row", [3, 2]),
    }


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pipeline.viz.foxglove_layout", description=__doc__.split("\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--spec", type=Path, help="a robot spec JSON (sims/robots/*.json)")
    src.add_argument("--log", type=Path, help="an fbid log: its robot and joint order")
    p.add_argument("-o", "--out", type=Path, required=True, help="the layout file to write")
    args = p.parse_args(argv)
    try:
        if args.spec is not None:
            spec, joints = RobotSpec.from_json_file(args.spec), None
        else:
            from ..io import open_log

            with open_log(args.log) as log:
                spec, joints = log.header.robot_spec, log.header.joint_names
        from ..io.files import write_text_atomic

        write_text_atomic(args.out, json.dumps(foxglove_layout(spec, joints), indent=2) + "\n")
    except FbidError as err:
        print(f"foxglove_layout: {err}", file=sys.stderr)
        return err.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
