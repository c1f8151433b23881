"""docs/foxglove_layout.json: the Foxglove layout for a `robofish run` trace.

    .venv/bin/python -m studies.foxglove_layout        # rewrites the JSON file

The file is in the format Foxglove exports and its "Import from file..." reads (panel
configurations by panel id, and a tree of splits), as the layouts of foxglove-sdk's own
examples are; each panel's configuration is built with foxglove-sdk's layout types
(foxglove.layouts), so that its keys are the ones Foxglove defines.
tests/test_foxglove_layout.py checks that the JSON file is what this script writes and
that every topic and field it shows is in a trace.  docs/foxglove.md says what it shows.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import foxglove.layouts as fl

OUT = Path(__file__).resolve().parent.parent / "docs" / "foxglove_layout.json"

JOINT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728")
# panel id -> (title, y-axis unit, [(message path, legend label[, {PlotSeries options}])]); a path is
# TOPIC.FIELD[index].  The joints: the pike's own angles, the N-CPG's command dashed in the same colour.
# Index bases: Foxglove's message paths index a message's arrays from 0 (joint_angle[0] is joint 1),
# the FMI variables, the CSV of `robofish trace csv`, the scenarios and the plots number the joints
# from 1 (joint_angle[1]); the trace's schemas hold arrays, so the paths cannot say [1]: the legends
# and the panel title say which joint a path is (docs/foxglove.md, "Index bases")
PLOTS = {
    "Plot!speeds": ("Head velocity, head frame (m/s)", "m/s",
                    [("/signals.u", "u (forward)"), ("/signals.v", "v (lateral)")]),
    "Plot!power": ("Motor power (W)", "W", [("/signals.power", "power")]),
    "Plot!joints": ("Joint angles (rad): the pike's, the command dashed; path [0] = joint 1", "rad",
                    [(f"/signals.joint_angle[{i}]", f"joint {i + 1} ([{i}])", {"color": JOINT_COLORS[i]})
                     for i in range(4)]
                    + [(f"/signals.theta[{i}]", f"command {i + 1} ([{i}])",
                        {"color": JOINT_COLORS[i], "line_style": "dashed"})
                       for i in range(4)]),
}
SCENE_TOPICS = ("/scene/body", "/scene/trail", "/scene/current")
LOG_TOPIC = "/log"


def _config(model) -> dict:
    """A foxglove.layouts configuration as the JSON object Foxglove stores (None left out)."""
    return json.loads(model.to_json())


def panels() -> dict[str, dict]:
    three_d = _config(fl.ThreeDeeConfig(
        follow_tf="head", follow_mode="follow-position", fixed_frame="world",
        camera_state=fl.ThreeDeeCameraState(distance=2.5, perspective=True, phi=50.0, theta_offset=-60.0,
                                            target_offset=(0.0, 0.0, 0.0), fovy=45.0, near=0.01, far=500.0),
        scene=fl.BaseRendererSceneSettings(transforms=fl.BaseRendererTransforms(
            show_label=False, axis_size=0.05, line_width=1.0)),
        layers={"grid": fl.BaseRendererGridLayerSettings(layer_id="foxglove.Grid", frame_id="world", size=20.0,
                                                        divisions=40, line_width=1.0, color="#6b7b8c80",
                                                        visible=True)},
        topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in SCENE_TOPICS}))
    out = {"3D!fish": dict(three_d, foxglovePanelTitle="The fish (follows the head)")}
    for pid, (title, unit, series) in PLOTS.items():
        out[pid] = dict(_config(fl.PlotConfig(
            paths=[fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime", enabled=True,
                                 **(options[0] if options else {}))
                   for path, label, *options in series],
            show_legend=True, legend_display="floating", y_axis_label=unit, x_axis_val="timestamp",
            is_synced=True)), foxglovePanelTitle=title)
    out["Log!events"] = dict(_config(fl.LogConfig(topic_to_render=LOG_TOPIC, min_log_level=1, search_terms=[],
                                                  name_filter={})),
                             foxglovePanelTitle="Events: schedule, controller, disturbances, end of run")
    return out


def layout() -> dict:
    return {
        "configById": panels(),
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": {  # 3D over the log on the left; the three plots stacked on the right
            "direction": "row", "splitPercentage": 60,
            "first": {"direction": "column", "splitPercentage": 75, "first": "3D!fish", "second": "Log!events"},
            "second": {"direction": "column", "splitPercentage": 33.3, "first": "Plot!speeds",
                       "second": {"direction": "column", "splitPercentage": 50, "first": "Plot!power",
                                  "second": "Plot!joints"}},
        },
    }


def layout_json() -> str:
    return json.dumps(layout(), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m studies.foxglove_layout", description=__doc__.split("\n\n")[0])
    ap.parse_args(argv)
    OUT.write_text(layout_json())
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
