"""The pike's body as drawn: its geometry (from the Pike FMU's parameters) and the poses
of the head and the four tail links, computed from the head pose and the joint angles.

The chain is planar and its kinematics exact (fmu_src/pike/doc.md, "Bodies and
kinematics"): body 0 is the head (origin at its midpoint, heading psi), joint 1 sits at
(-head_length/2, 0) in the head frame, link b starts at joint b and points backwards
along -e_b, e_b = (cos Theta_b, sin Theta_b) with Theta_b = psi + theta_1 + ... +
theta_b, and joint b+1 = joint b - link_length[b] e_b; the caudal fin (chord c, span b
from fin_area and fin_aspect_ratio) starts at the rear end of link 4.

Which joint angles: over a communication step the pike moves its joints by the expansion
theta + dtheta tau + ddtheta tau^2 / 2 of the inputs set at the step's start
(doc.md, "Integration and communication steps"), so at the end of the step its body has
the angles `body_joint_angles` returns, not the N-CPG's new outputs (they differ by
about 1e-3 rad at 10 ms); with them the links' centres of mass reproduce the FMU's
com_x, com_y to round-off (tests/test_trace.py).

Frames, as the trace's /tf names them: `head` (child of `world`: x, y, psi), `link1`
(child of `head`: at joint 1, turned by theta_1), `link2` .. `link4` (each the child of
the link ahead: at its rear end, turned by theta_b).  Each link frame has its origin at
the joint in front of the link, the link extending along its -x axis.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import Callable, Mapping

import numpy as np

from ..task.paper import JOINTS

GEOMETRY_PARAMETERS = ("head_length", "head_width", "head_height", "link_length", "link_width", "link_height",
                       "fin_area", "fin_aspect_ratio")
FRAMES = ("head",) + tuple(f"link{i}" for i in range(1, JOINTS + 1))


@dataclass(frozen=True)
class BodyGeometry:
    """Lengths (m) and the fin's area (m2) and aspect ratio, as the Pike FMU has them."""

    head_length: float
    head_width: float
    head_height: float
    link_length: tuple[float, ...]
    link_width: tuple[float, ...]
    link_height: tuple[float, ...]
    fin_area: float
    fin_aspect_ratio: float

    @property
    def fin_span(self) -> float:
        return math.sqrt(self.fin_aspect_ratio * self.fin_area)

    @property
    def fin_chord(self) -> float:
        return self.fin_area / self.fin_span

    @property
    def length(self) -> float:
        """Nose to the fin's trailing edge, straight."""
        return self.head_length + sum(self.link_length) + self.fin_chord

    @classmethod
    def from_parameters(cls, value: Callable[[str], float]) -> "BodyGeometry":
        """From `value(name)` of the Pike's parameters (name[i] for the per-link ones)."""
        per_link = lambda n: tuple(float(value(f"{n}[{i}]")) for i in range(1, JOINTS + 1))  # noqa: E731
        return cls(float(value("head_length")), float(value("head_width")), float(value("head_height")),
                   per_link("link_length"), per_link("link_width"), per_link("link_height"),
                   float(value("fin_area")), float(value("fin_aspect_ratio")))

    @classmethod
    def of_system(cls, system) -> "BodyGeometry":
        """The geometry a `PikeSystem` simulates: the Pike FMU's start values with the
        system's parameter overrides."""
        m = system.master
        pike = m.fmus[m.names.index("pike")]
        overrides = system.pike_parameters
        return cls.from_parameters(lambda n: overrides.get(n, pike.variables[n].start))

    @classmethod
    def of_fmu(cls, path) -> "BodyGeometry":
        """The start values of a Pike FMU file."""
        from fmpy import read_model_description
        start = {v.name: v.start for v in read_model_description(str(path)).modelVariables}
        return cls.from_parameters(lambda n: float(start[n]))

    def to_metadata(self) -> dict[str, str]:
        return {k: json.dumps(v) for k, v in asdict(self).items()}

    @classmethod
    def from_metadata(cls, md: Mapping[str, str]) -> "BodyGeometry":
        vals = {k: json.loads(md[k]) for k in GEOMETRY_PARAMETERS}
        return cls(**{k: tuple(v) if isinstance(v, list) else float(v) for k, v in vals.items()})

    # ------------------------------------------------------------------ shapes in the body frames

    def head_outline(self, n: int = 24) -> np.ndarray:
        """(n, 2) ellipse of the head's planform in the head frame."""
        a = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
        return np.column_stack([0.5 * self.head_length * np.cos(a), 0.5 * self.head_width * np.sin(a)])

    def link_outline(self, b: int) -> np.ndarray:
        """(4, 2) planform of link b (1..4) in its frame: from the joint (x = 0) back to
        x = -link_length[b], its width link_width[b] (the model's elliptic cylinder)."""
        ln, w = self.link_length[b - 1], self.link_width[b - 1]
        return np.array([[0.0, w / 2], [-ln, w / 2], [-ln, -w / 2], [0.0, -w / 2]])

    def fin_side(self) -> np.ndarray:
        """(4, 2) side view (x, z) of the caudal fin in the link-4 frame: a trapezoid of
        chord c behind the end of link 4, spans 0.5 b at its root and 1.5 b at its
        trailing edge (so its mean span is b and its area fin_area)."""
        x0, c, b = -self.link_length[-1], self.fin_chord, self.fin_span
        return np.array([[x0, 0.25 * b], [x0 - c, 0.75 * b], [x0 - c, -0.75 * b], [x0, -0.25 * b]])

    def outlines_world(self, x: float, y: float, psi: float, theta) -> tuple[list[np.ndarray], np.ndarray]:
        """The planform (top view) in world coordinates at one pose: the head's and each
        link's outline, (k, 2) arrays, and the fin as a (2, 2) segment (root, trailing edge)."""
        pos, head = link_frames(np.array([x]), np.array([y]), np.array([psi]), np.asarray(theta, float)[None, :],
                                self)
        shapes = [self.head_outline()] + [self.link_outline(b) for b in range(1, JOINTS + 1)]
        out = []
        for k, s in enumerate(shapes):
            c, sn = math.cos(head[0, k]), math.sin(head[0, k])
            out.append(pos[0, k] + s @ np.array([[c, sn], [-sn, c]]))
        c4, s4 = math.cos(head[0, -1]), math.sin(head[0, -1])
        root = pos[0, -1] - self.link_length[-1] * np.array([c4, s4])
        return out, np.array([root, root - self.fin_chord * np.array([c4, s4])])


def link_frames(x, y, psi, theta, geom: BodyGeometry) -> tuple[np.ndarray, np.ndarray]:
    """World poses of the frames `head`, `link1` .. `link4` (module docstring) over n
    samples: origins (n, 5, 2) and headings (n, 5).  x, y, psi: (n,); theta: (n, 4)."""
    x, y, psi = (np.asarray(a, float) for a in (x, y, psi))
    theta = np.asarray(theta, float)
    heading = psi[:, None] + np.concatenate([np.zeros((len(psi), 1)), np.cumsum(theta, axis=1)], axis=1)
    pos = np.empty((len(psi), JOINTS + 1, 2))
    pos[:, 0, 0], pos[:, 0, 1] = x, y
    pos[:, 1, 0] = x - 0.5 * geom.head_length * np.cos(psi)
    pos[:, 1, 1] = y - 0.5 * geom.head_length * np.sin(psi)
    for b in range(1, JOINTS):  # joint b+1 = joint b - l_b e_b
        pos[:, b + 1, 0] = pos[:, b, 0] - geom.link_length[b - 1] * np.cos(heading[:, b])
        pos[:, b + 1, 1] = pos[:, b, 1] - geom.link_length[b - 1] * np.sin(heading[:, b])
    return pos, heading


def body_joint_angles(theta, dtheta, ddtheta, h: float, before=None) -> np.ndarray:
    """(n, 4) joint angles of the pike's body after n consecutive steps of size h whose
    rows hold the N-CPG's theta, dtheta, ddtheta at each step's end (the pike's inputs for
    the next step): row i's angles are the expansion of row i-1's over h.  `before`:
    (theta, dtheta, ddtheta) of the step before the first row; None: the first row as it is
    (the start of a run, where the pike was initialised with the N-CPG's outputs)."""
    theta, dtheta, ddtheta = (np.asarray(a, float) for a in (theta, dtheta, ddtheta))
    out = np.empty_like(theta)
    out[1:] = theta[:-1] + h * dtheta[:-1] + 0.5 * h * h * ddtheta[:-1]
    if before is None:
        out[:1] = theta[:1]
    else:
        th0, dth0, ddth0 = (np.asarray(a, float) for a in before)
        out[0] = th0 + h * dth0 + 0.5 * h * h * ddth0
    return out


def chain_points(x, y, psi, theta, geom: BodyGeometry) -> np.ndarray:
    """(n, 7, 2) world positions along the body: the nose, joints 1-4, the rear end of
    link 4 (the fin's root) and the fin's trailing edge."""
    pos, heading = link_frames(x, y, psi, theta, geom)
    e = lambda a: np.stack([np.cos(a), np.sin(a)], axis=-1)  # noqa: E731
    nose = pos[:, 0] + 0.5 * geom.head_length * e(heading[:, 0])
    root, tip = _fin_ends(pos, heading, geom)
    return np.concatenate([nose[:, None], pos[:, 1:], root[:, None], tip[:, None]], axis=1)


def fin_trailing_edge(x, y, psi, theta, geom: BodyGeometry) -> np.ndarray:
    """(n, 2): `chain_points(...)[:, -1]`, the same numbers, without the other points."""
    return _fin_ends(*link_frames(x, y, psi, theta, geom), geom)[1]


def _fin_ends(pos: np.ndarray, heading: np.ndarray, geom: BodyGeometry) -> tuple[np.ndarray, np.ndarray]:
    """The fin's root and trailing edge (n, 2) from `link_frames`."""
    e4 = np.stack([np.cos(heading[:, -1]), np.sin(heading[:, -1])], axis=-1)
    root = pos[:, -1] - geom.link_length[-1] * e4
    return root, root - geom.fin_chord * e4
