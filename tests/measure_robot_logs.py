"""The numbers of the README's "Your robot's logs" section, measured: ``python tests/measure_robot_logs.py [OUT_DIR]``.

Records the biped's 3 s stepping and squat and the 2 s sways of Solo 12 and Talos (``example-robot-data``), exports
them with standard topics only, replays each copy and prints, per case: the contact agreement with the truth, the
per-foot force error RMS of each source as a fraction of m g, and the largest per-joint RMS of ``tau - tau_id``,
of its model residual and of its internal-force part (N m). The tests (``tests/pipeline/test_robot_logs*.py``)
assert bounds on the same quantities.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import pandas as pd
from robot_logs import compare_with_truth, moment_rms_fraction, with_foot_sensors

from pipeline import LogWriter
from pipeline.cli import main
from sims.robots import ROBOTS_DIR
from sims.robots.external import EXTERNAL_ROBOTS, export_external_log
from sims.ros_export import EPOCH_NS, ExportNoise, standard_topics_of_log, write_standard_log
from sims.run import McapSink, prepare, simulate
from sims.scenarios import get_scenario

IMU = {"accel_mps2": 0.02, "accel_bias_mps2": 0.02, "gyro_radps": 0.002}
JOINTS = {"q_rad": 2e-4, "v_radps": 0.02, "tau_Nm": 0.5}
MOCAP = {"base_position_m": 5e-4, "base_rotation_rad": 2e-3}
BIPED_FEET = ["l_foot", "r_foot"]


def record(scenario: str, duration_s: float, out: Path) -> Path:
    path = out / f"{scenario}.mcap"
    if not path.exists():
        setup = prepare(get_scenario(scenario), "pdff", duration_s=duration_s)
        with LogWriter(path, setup.header) as w:
            simulate(setup, McapSink(w))
    return path


def replay(path: Path, out: Path, *args: str) -> tuple[pd.DataFrame, dict]:
    assert main(["replay", str(path), "--quiet", "--table", f"{out}.parquet", "--summary", f"{out}.json", *args]) == 0
    return pd.read_parquet(f"{out}.parquet"), json.loads(Path(f"{out}.json").read_text())


def line(label: str, log: Path, table: pd.DataFrame, summary: dict, feet: list[str], six_d: bool = False) -> str:
    c = compare_with_truth(log, table, feet, EPOCH_NS)
    forces = " ".join(f"{k} {c.rms_fraction(k):.4f}" for k in c.errors)
    res = " ".join(f"{k.removesuffix('_rms_Nm')} {max(summary[k].values()):.3g}"
                   for k in ("tau_residual_rms_Nm", "tau_model_residual_rms_Nm", "tau_internal_rms_Nm"))
    moment = f" moments(eq17_smooth) {moment_rms_fraction(log, table, feet, EPOCH_NS):.4f}" if six_d else ""
    return f"{label:44s} contacts {c.agreement:.4f}  m g: {forces}{moment}  N m: {res}"


def biped_cases(out: Path) -> list[str]:
    step, squat = record("biped_stepping", 3.0, out), record("biped_squat_slow", 3.0, out)
    prof = ["--profile", str(ROBOTS_DIR / "biped.profile.toml")]
    cases = [
        ("stepping", step, {}, []), ("squat", squat, {}, []),
        ("stepping, joints+mocap+IMU noise", step, {"noise": ExportNoise(**JOINTS, **MOCAP, **IMU, seed=1)}, []),
        ("squat, joints+mocap+IMU noise", squat, {"noise": ExportNoise(**JOINTS, **MOCAP, **IMU, seed=1)}, []),
        ("squat, mocap 0.5 mm + IMU noise", squat, {"noise": ExportNoise(base_position_m=5e-4, **IMU, seed=2)}, []),
        ("squat, mocap 0.5 mm, --base-acceleration derivative", squat,
         {"noise": ExportNoise(base_position_m=5e-4, **IMU, seed=2)}, ["--base-acceleration", "derivative"]),
        ("stepping, IMU only (no pose)", step, {"pose": False}, []),
        ("stepping, --resample-hz 250", step, {}, ["--resample-hz", "250"]),
    ]
    lines = []
    for k, (label, log, options, args) in enumerate(cases):
        path = write_standard_log(out / f"biped_{k}.bag", standard_topics_of_log(log), "ros1", pose_every=2,
                                  drop_fraction=0.02, **options)
        lines.append(line(label, log, *replay(path, out / f"biped_{k}", *prof, *args), BIPED_FEET))
    data = with_foot_sensors(step, standard_topics_of_log(step), ["l_foot"], ["r_foot"])
    path = write_standard_log(out / "biped_sensors.bag", data, "ros1", pose_every=2, drop_fraction=0.02)
    lines.append(line("stepping, l_foot F/T sensor, r_foot flag", step, *replay(path, out / "sensors", *prof),
                      BIPED_FEET))
    return lines


def external_cases(out: Path) -> list[str]:
    logs = {"solo12": record("solo12_sway", 2.0, out), "talos_reduced": record("talos_squat", 2.0, out)}
    noise = {"solo12": ExportNoise(q_rad=2e-4, v_radps=0.02, tau_Nm=0.01, seed=1),
             "talos_reduced": ExportNoise(**JOINTS, seed=1)}
    lines = []
    for name, log in logs.items():
        robot = EXTERNAL_ROBOTS[name]
        feet = [f.name for f in robot.feet]
        for label, options in (("", {}), (", joint noise", {"noise": noise[name]})):
            path = export_external_log(log, out / f"{name}{label.strip(', ').replace(' ', '_')}.bag", "ros1",
                                       pose_every=2, drop_fraction=0.02, **options)
            res = replay(path, out / f"{name}_{len(lines)}", "--profile", str(robot.profile_path))
            lines.append(line(f"{name}{label}", log, *res, feet, six_d=name == "talos_reduced"))
    return lines


if __name__ == "__main__":
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="fbid_robot_logs_"))
    out.mkdir(parents=True, exist_ok=True)
    for text in biped_cases(out) + external_cases(out):
        print(text, flush=True)
