"""io/cdr.py's fixed CDR layouts give, byte for byte, what mcap-ros2-support's own
serializer writes for the same message (alignment after strings of any length, mixed
types, one column filling several fields), and the trace's /tf and /joint_states layouts
are those of their ros2msg schemas."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from mcap_ros2._dynamic import serialize_dynamic

from robofish_cosim.io.cdr import CdrLayout
from robofish_cosim.io.scene_schemas import FRAME_TRANSFORMS_SCHEMA, JOINT_STATES_SCHEMA

ITEM = "string label\nint32 count\nfloat64 value\nuint32 flags\nfloat64 other"
SCHEMA = f"builtin_interfaces/Time stamp\ntest_msgs/Item[] items\nfloat64 tail\n{'=' * 80}\n" \
         f"MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n{'=' * 80}\nMSG: test_msgs/Item\n{ITEM}\n"


@settings(max_examples=50, deadline=None)
@given(labels=st.lists(st.text("abcxyz_", max_size=11), min_size=1, max_size=4), n=st.integers(1, 5),
       seed=st.integers(0, 2**32 - 1))
def test_a_layout_encodes_what_the_ros2_serializer_writes(labels, n, seed):
    rng = np.random.default_rng(seed)
    layout = CdrLayout()
    layout.field("<i4", "sec")
    layout.field("<u4", "nanosec")
    layout.constant("<u4", len(labels))
    for i, label in enumerate(labels):
        layout.string(label)
        layout.field("<i4", "count")  # one column, every item
        layout.field("<f8", f"value{i}")
        layout.constant("<u4", 7 + i)
        layout.field("<f8", "other")
    layout.constant("<f8", 2.5)
    columns = {"sec": rng.integers(0, 2**31, n), "nanosec": rng.integers(0, 10**9, n),
               "count": rng.integers(-2**31, 2**31, n), "other": rng.normal(size=n),
               **{f"value{i}": rng.normal(size=n) for i in range(len(labels))}}
    got = layout.encode(columns)
    serialize = serialize_dynamic("test_msgs/msg/Batch", SCHEMA)["test_msgs/msg/Batch"]
    for k in range(n):
        want = serialize({"stamp": {"sec": int(columns["sec"][k]), "nanosec": int(columns["nanosec"][k])},
                          "items": [{"label": label, "count": int(columns["count"][k]),
                                     "value": float(columns[f"value{i}"][k]), "flags": 7 + i,
                                     "other": float(columns["other"][k])} for i, label in enumerate(labels)],
                          "tail": 2.5})
        assert got[k] == want
    assert all(len(m) == layout.size for m in got)


def test_columns_must_match_the_layout():
    layout = CdrLayout()
    layout.field("<f8", "x")
    with pytest.raises(ValueError, match=r"\['y'\] do not match the layout's \['x'\]"):
        layout.encode({"y": np.zeros(2)})


@pytest.mark.parametrize("schema", [FRAME_TRANSFORMS_SCHEMA, JOINT_STATES_SCHEMA], ids=lambda s: s.name)
def test_the_scene_schemas_are_ones_the_ros2_serializer_reads(schema):
    """Foxglove recognises these by name (docs.foxglove.dev, "ROS 2" row of each schema)."""
    assert schema.name.startswith("foxglove_msgs/msg/") and schema.encoding == "ros2msg"
    assert schema.name in serialize_dynamic(schema.name, schema.data.decode())
