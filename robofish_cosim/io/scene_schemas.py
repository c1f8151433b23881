"""The schemas of the 3D scene's messages: /tf and /joint_states as ROS 2 messages
(ros2msg, as rosbag2 writes them), SceneUpdate's protobuf class built from foxglove-sdk's
own schema, and which topic carries which.
"""
from __future__ import annotations

import functools

import foxglove
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

TOPICS = {"/tf": "foxglove_msgs/msg/FrameTransforms", "/joint_states": "foxglove_msgs/msg/JointStates",
          "/joint_command": "foxglove_msgs/msg/JointStates",
          "/scene/body": "foxglove.SceneUpdate", "/scene/trail": "foxglove.SceneUpdate",
          "/scene/current": "foxglove.SceneUpdate"}


_ROS2_SEPARATOR = "=" * 80
_ROS2_DEPENDENCIES = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w",
    "foxglove_msgs/FrameTransform": "builtin_interfaces/Time timestamp\nstring parent_frame_id\nstring child_frame_id\n"
                                    "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation",
    "foxglove_msgs/JointState": "string name\nfloat64 position\nfloat64 velocity\nfloat64 acceleration\n"
                                "float64 effort  # N m (NaN: no torque recorded, or a command)",
}


def _ros2_schema(name: str, definition: str, dependencies: list[str]) -> foxglove.Schema:
    """A ros2msg schema as rosbag2 writes them: the message, then each type it uses."""
    text = "\n".join([definition] + [f"{_ROS2_SEPARATOR}\nMSG: {d}\n{_ROS2_DEPENDENCIES[d]}" for d in dependencies])
    return foxglove.Schema(name=name, encoding="ros2msg", data=(text + "\n").encode())


FRAME_TRANSFORMS_SCHEMA = _ros2_schema(
    TOPICS["/tf"], "foxglove_msgs/FrameTransform[] transforms",
    ["foxglove_msgs/FrameTransform", "builtin_interfaces/Time", "geometry_msgs/Vector3", "geometry_msgs/Quaternion"])
JOINT_STATES_SCHEMA = _ros2_schema(
    TOPICS["/joint_states"], "builtin_interfaces/Time timestamp\nfoxglove_msgs/JointState[] joints",
    ["builtin_interfaces/Time", "foxglove_msgs/JointState"])


@functools.cache
def protobuf_class(sdk_type):
    """The protobuf message class of one of foxglove-sdk's well-known types, built from the
    schema the SDK writes (its FileDescriptorSet): the /scene/trail message is kept and
    filled in place, and serialized by protobuf (upb), rather than built again as the
    SDK's objects for every message.  Returns (class, schema)."""
    schema = sdk_type.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name)), schema
