"""The fish's body as Foxglove scene entities (/scene/body): the head, the four links and the
caudal fin in the shapes of cosim/body.py, each with its planform outline, locked to its frame.
"""
from __future__ import annotations

import math

import numpy as np
from foxglove.messages import (Color, CylinderPrimitive, LinePrimitive, LinePrimitiveLineType, Point3, Pose,
                               Quaternion, SceneEntity, SpherePrimitive, Timestamp, TriangleListPrimitive,
                               Vector3)

from ..task.paper import JOINTS
from ..cosim.body import BodyGeometry

BODY_COLOR = Color(r=0.95, g=0.55, b=0.15, a=0.85)
FIN_COLOR = Color(r=0.85, g=0.3, b=0.05, a=0.9)
OUTLINE_COLOR = Color(r=0.1, g=0.1, b=0.1, a=1.0)
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
ORIGIN = Vector3(x=0.0, y=0.0, z=0.0)


def _loop(points_xy: np.ndarray, z: float) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.004, color=OUTLINE_COLOR,
                         points=[Point3(x=float(px), y=float(py), z=z) for px, py in points_xy])


def body_entities(body: BodyGeometry, stamp: Timestamp) -> list[SceneEntity]:
    """The head, the links and the fin, each locked to its frame (see cosim/body.py)."""
    ents = [SceneEntity(timestamp=stamp, frame_id="head", id="head", frame_locked=True,
                        spheres=[SpherePrimitive(pose=Pose(position=ORIGIN, orientation=IDENTITY), color=BODY_COLOR,
                                                 size=Vector3(x=body.head_length, y=body.head_width,
                                                              z=body.head_height))],
                        lines=[_loop(body.head_outline(), 0.5 * body.head_height + 0.002)])]
    along_x = Quaternion(x=0.0, y=math.sqrt(0.5), z=0.0, w=math.sqrt(0.5))  # the cylinder's axis (z) onto -x..x
    for b in range(1, JOINTS + 1):
        ln, w, h = body.link_length[b - 1], body.link_width[b - 1], body.link_height[b - 1]
        ents.append(SceneEntity(
            timestamp=stamp, frame_id=f"link{b}", id=f"link{b}", frame_locked=True,
            cylinders=[CylinderPrimitive(pose=Pose(position=Vector3(x=-0.5 * ln, y=0.0, z=0.0), orientation=along_x),
                                         size=Vector3(x=h, y=w, z=ln), bottom_scale=1.0, top_scale=1.0,
                                         color=BODY_COLOR)],
            lines=[_loop(body.link_outline(b), 0.5 * h + 0.002)]))
    fin = body.fin_side()  # (x, z) corners in the link-4 frame
    corners = [Point3(x=float(px), y=0.0, z=float(pz)) for px, pz in fin]
    ents.append(SceneEntity(
        timestamp=stamp, frame_id="link4", id="fin", frame_locked=True,
        triangles=[TriangleListPrimitive(pose=Pose(position=ORIGIN, orientation=IDENTITY), color=FIN_COLOR,
                                         points=[corners[0], corners[1], corners[2],
                                                 corners[0], corners[2], corners[3]])],
        lines=[LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.004, color=OUTLINE_COLOR,
                             points=corners)]))
    return ents
