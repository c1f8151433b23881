"""docs/foxglove_layout.json: what studies/foxglove_layout.py writes, and every topic, field and
frame it shows is in the trace of a run."""
from __future__ import annotations

import importlib.util
import json

import pytest

from robofish_cosim.io.channels import parse_ros2msg
from robofish_cosim.io.trace_reader import read_trace
from robofish_cosim.paths import ROOT, SCENARIO_DIR

DOCS = ROOT / "docs"


def _generator():
    spec = importlib.util.spec_from_file_location("foxglove_layout", ROOT / "studies" / "foxglove_layout.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    from robofish_cosim.experiments.single_run.run import run_scenario
    out = tmp_path_factory.mktemp("run")
    run_scenario(SCENARIO_DIR / "head_on_current.toml", out, duration=0.5, plots=False)
    return read_trace(out / "trace.mcap")


def test_the_layout_file_is_what_its_script_writes():
    assert (DOCS / "foxglove_layout.json").read_text() == _generator().layout_json()


def _panels(node):
    if isinstance(node, str):
        yield node
    else:
        yield from _panels(node["first"])
        yield from _panels(node["second"])


def test_every_plotted_field_and_shown_topic_is_in_a_trace(trace):
    layout = json.loads((DOCS / "foxglove_layout.json").read_text())
    config = layout["configById"]
    assert sorted(_panels(layout["layout"])) == sorted(config)  # every panel placed, once
    assert {pid.split("!")[0] for pid in config} == {"3D", "Plot", "Log"}
    paths = [s["value"] for pid, c in config.items() if pid.startswith("Plot!") for s in c["paths"]]
    assert {"/signals.u", "/signals.v", "/signals.power", "/signals.joint_angle[0]", "/signals.joint_angle[3]",
            "/signals.theta[0]", "/signals.theta[3]"} <= set(paths)  # the pike's joints, and the command
    for path in paths:
        topic, field = path.split(".", 1)
        name, _, index = field.partition("[")
        fields = dict(parse_ros2msg(trace.channels[topic]["schema"]))
        assert name in fields, path
        assert (int(index.rstrip("]")) < fields[name]) if index else fields[name] == 1, path
    three_d = config["3D!fish"]
    for topic in three_d["topics"]:
        assert trace.channels[topic]["schema_name"] == "foxglove.SceneUpdate", topic
    assert trace.channels["/tf"]["schema_name"] == "foxglove_msgs/msg/FrameTransforms"
    assert (three_d["followTf"], three_d["fixedFrame"]) == ("head", "world")
    assert trace.channels[config["Log!events"]["topicToRender"]]["schema_name"] == "foxglove.Log"
