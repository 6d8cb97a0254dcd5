"""The ISO 9283 test cube, its diagonal test plane, the five pose points and the test paths.

The cube is axis-aligned in base_link with the tool pointing down (rpy 0, 180 deg, 0), the
orientation of the paper's circle. Its test plane is the diagonal plane through the edges
C1-C2 (bottom, x low) and C7-C8 (top, x high); P1 is its centre and P2-P5 lie on its diagonals at
10 % of the diagonal's length from the corners (ISO 9283:1998, 6.2). The test paths in that plane
(inferred where the standard's figures were not at hand; docs/iso9283.md): a line P2 -> P4
through P1, a circle of diameter 80 % of the cube's edge about P1, one of 10 % of that, and a
rectangle through P2-P5 for the corner figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vs6577_kinematics.ik_batch import inverse_batch
from vs6577_kinematics.model import VS6577, RobotModel
from vs6577_kinematics.pose import pose_matrix

DOWN = (0.0, math.pi, 0.0)


@dataclass(frozen=True)
class Cube:
    centre: tuple[float, float, float]
    size: float

    @property
    def corners(self) -> np.ndarray:
        """C1, C2, C7, C8: the test plane's corners, in order around it."""
        x, y, z = self.centre
        h = self.size / 2.0
        return np.array([[x - h, y - h, z - h], [x - h, y + h, z - h], [x + h, y + h, z + h], [x + h, y - h, z + h]])

    @property
    def plane(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(P1, u, w): the plane's centre and two unit vectors spanning it (u along y, w across)."""
        return np.array(self.centre), np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 1.0]) / math.sqrt(2.0)

    @property
    def normal(self) -> np.ndarray:
        _, u, w = self.plane
        return np.cross(u, w)

    def pose_points(self) -> np.ndarray:
        """P1..P5: the centre, then one point on each diagonal, 10 % of its length in from a corner."""
        c = np.array(self.centre)
        corners = self.corners
        inset = [k + 0.1 * (corners[(i + 2) % 4] - k) for i, k in enumerate(corners)]  # 10 % of the diagonal
        return np.vstack([c, inset])

    def reachable(self, model: RobotModel = VS6577, per_edge: int = 7) -> bool:
        """One IK branch reaches every point of a grid through the cube (tool down) within the
        joint limits and with the wrist 5 deg clear of its singularity: a path anywhere in the
        cube then keeps its branch."""
        g = np.linspace(-0.5, 0.5, per_edge) * self.size
        X, Y, Z = np.meshgrid(g, g, g, indexing="ij")
        pts = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1) + np.array(self.centre)
        T = np.broadcast_to(pose_matrix((0.0, 0.0, 0.0), rpy=DOWN), (len(pts), 4, 4)).copy()
        T[:, :3, 3] = pts
        sols = inverse_batch(T, model)
        ok = ~np.isnan(sols).any(axis=2) & (np.abs(np.sin(sols[:, :, 4])) > math.sin(math.radians(5.0)))
        return bool(ok.all(axis=0).any())


def largest_cube(model: RobotModel = VS6577, y: float = 0.0) -> Cube:
    """The largest reachable cube (tool down) over a grid of centres in the plane y = ``y``: the
    size found by bisection at each centre to 1 mm."""
    best = Cube((0.4, y, 0.5), 0.0)
    for x in np.arange(0.20, 0.66, 0.02):
        for z in np.arange(0.15, 0.86, 0.02):
            lo, hi = best.size, 0.6
            if not Cube((float(x), y, float(z)), lo + 1e-3).reachable(model):
                continue
            while hi - lo > 1e-3:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if Cube((float(x), y, float(z)), mid).reachable(model) else (lo, mid)
            best = Cube((round(float(x), 4), y, round(float(z), 4)), round(lo, 4))
    return best


def _rpy_deg() -> list[float]:
    return [math.degrees(a) for a in DOWN]


def _line(name: str, p: np.ndarray, speed: float) -> dict[str, object]:
    return {"name": name, "line": {"xyz": [float(v) for v in p]}, "speed": speed, "accel": 4.0 * speed}


def path_specs(cube: Cube, speed: float) -> dict[str, dict[str, object]]:
    """The test paths at one path speed (m/s) as path data (``paths.parse``): each starts from home,
    approaches its first point in joint space, runs the test segment named ``test`` (or the
    rectangle's ``side_1..4``), and returns home."""
    p1, u, _ = cube.plane
    pts = cube.pose_points()
    approach_speed = {"speed": 0.3, "accel": 0.3}

    def wrap(first: np.ndarray, body: list[dict[str, object]]) -> dict[str, object]:
        approach = {"name": "approach", "move_pose": {"xyz": [float(v) for v in first], "rpy_deg": _rpy_deg()}}
        home = {"name": "home", "move_joint": "start"}
        return {"start": "home", "segments": [approach | approach_speed, *body, home | approach_speed]}

    out: dict[str, dict[str, object]] = {"line": wrap(pts[1], [_line("test", pts[3], speed)])}
    for name, diameter in (("circle_large", 0.8 * cube.size), ("circle_small", 0.08 * cube.size)):
        r = diameter / 2.0
        start = p1 + r * u
        circle = {
            "name": "test",
            "circle": {"centre": [float(v) for v in p1], "normal": [float(v) for v in cube.normal], "radius": r},
            "speed": speed,
            "accel": 4.0 * speed,
        }
        out[name] = wrap(start, [circle])
    sides = [_line(f"side_{k + 1}", pts[1 + (k + 1) % 4], speed) for k in range(4)]
    out["rectangle"] = wrap(pts[1], sides)
    return out


def pose_spec(cube: Cube, dwell_s: float = 1.0) -> dict[str, object]:
    """P1..P5 visited in turn, each held ``dwell_s`` (the pose test's cycle, 7.2)."""
    segs: list[dict[str, object]] = []
    for k, p in enumerate(cube.pose_points()):
        segs.append(
            {
                "name": f"to_P{k + 1}",
                "move_pose": {"xyz": [float(v) for v in p], "rpy_deg": _rpy_deg()},
                "speed": 0.3,
                "accel": 0.3,
            }
        )
        segs.append({"name": f"P{k + 1}", "dwell": {}, "duration_s": dwell_s})
    segs.append({"name": "home", "move_joint": "start", "speed": 0.3, "accel": 0.3})
    return {"start": "home", "segments": segs}
