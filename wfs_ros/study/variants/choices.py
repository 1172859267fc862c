"""The variant grid: hand points, glenoid frames, compression limits, the option and reading choices."""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ...conventions import PAPER_POSTURES_DEG
from ...core.constraints import CompressionLimit, GHCone, ellipse_polygon, jrf_gf_map
from ...core.problem import WFSOptions
from ..analysis import LOOSE, STRICT

POSTURES = tuple(PAPER_POSTURES_DEG)
MODES = ("disloc", "disloc+comp")


# --------------------------------------------------------------------------------------------
# hand points
# --------------------------------------------------------------------------------------------
#: body of the hand frame per backend (same frame: docs/frames.md, opensim_model.DEFAULT_HAND_POINT)
HAND_FRAME_BODY = {"opensim": "hand", "myoarm": "capitate_r"}
#: candidate hand points in the hand frame (m)
HAND_POINTS = {
    "wrist": (0.0, 0.0, 0.0),  # origin of the hand frame (capitate, distal end of the wrist)
    "com": (-0.00301314, -0.0424993, -0.00112205),  # MoBL-ARMS hand body mass centre
    "mcp3": (0.000717, -0.065529, 0.009155),  # centre of the 3rd MCP joint (the project's default)
    "handle": (0.053418, -0.084496, 0.009033),  # MoBL-ARMS marker "Handle" (on the hand body)
}
#: the hand's long axis (hand frame): from the wrist (frame origin) to MCP3
HAND_AXIS = np.asarray(HAND_POINTS["mcp3"]) / np.linalg.norm(HAND_POINTS["mcp3"])


def hand_point_xyz(name: str, shift_mm: float = 0.0) -> np.ndarray:
    """Hand point ``name`` moved ``shift_mm`` along :data:`HAND_AXIS` (positive: distal), hand frame, m."""
    if name not in HAND_POINTS:
        raise ValueError(f"unknown hand point {name!r}; choose one of {list(HAND_POINTS)}")
    return np.asarray(HAND_POINTS[name], float) + 1e-3 * float(shift_mm) * HAND_AXIS


# --------------------------------------------------------------------------------------------
# glenoid-fossa frames
# --------------------------------------------------------------------------------------------
FRAME_RULES = ("mesh", "rim")


@dataclass(frozen=True)
class Frame:
    """Glenoid-fossa frame variant.

    ``rule``: ``mesh`` = the frame of eq. (gh_frame) from the shipped landmarks
    (config/glenoid_landmarks.yaml); ``rim`` = x_GF along the normal of the least-squares plane
    of the whole fossa rim (:func:`~wfs_ros.models.landmarks.derive_myoarm_landmarks`, 3.9 deg
    from ``mesh``), y_GF = the landmarks' cranial axis made orthogonal to it.

    Then the normal x_GF is tilted ``version_deg`` towards anterior (-z_GF; z_GF points mostly
    posteriorly), i.e. a rotation about y_GF, and ``inclination_deg`` towards superior (+y_GF),
    a rotation about z_GF; the axis of the tilt is unchanged, the third axis turns with x_GF.
    """

    rule: str = "mesh"
    version_deg: float = 0.0
    inclination_deg: float = 0.0

    def __post_init__(self):
        if self.rule not in FRAME_RULES:
            raise ValueError(f"frame rule must be one of {FRAME_RULES}, got {self.rule!r}")

    @property
    def label(self) -> str:
        s = self.rule
        if self.version_deg:
            s += f" {'ant' if self.version_deg > 0 else 'post'}{abs(self.version_deg):g}"
        if self.inclination_deg:
            s += f" {'sup' if self.inclination_deg > 0 else 'inf'}{abs(self.inclination_deg):g}"
        return s


def tilt_normal(R: np.ndarray, toward: np.ndarray, deg: float) -> np.ndarray:
    """Frame ``R`` (columns x, y, z) with x turned by ``deg`` towards the unit column ``toward``
    (one of the other two axes, or its negative); a proper rotation in the plane of the two."""
    a = np.radians(deg)
    x = R[:, 0]
    d = np.asarray(toward, float)
    x2 = np.cos(a) * x + np.sin(a) * d
    d2 = np.cos(a) * d - np.sin(a) * x
    out = R.copy()
    out[:, 0] = x2
    k = int(np.argmax(np.abs(R.T @ d)))  # which column d is (up to sign)
    out[:, k] = d2 * np.sign(R[:, k] @ d)
    return out


_RIM_ROTATION: np.ndarray | None = None


def rim_rotation() -> np.ndarray:
    """Q with ``R_0_GF(rim) = R_0_GF(mesh) @ Q`` (constant: both frames are scapula-fixed)."""
    global _RIM_ROTATION
    if _RIM_ROTATION is None:
        from ...models.base import glenoid_frame
        from ...models.landmarks import derive_myoarm_landmarks, load_landmarks
        from ...models.myoarm import load_myoarm_mjmodel

        lm = load_landmarks()
        R_mesh = glenoid_frame(lm["gf1"], lm["gf2"], lm["gf3"])
        n = np.asarray(derive_myoarm_landmarks(load_myoarm_mjmodel())["rim_normal"], float)
        # orient the rim normal like the landmarks' x_GF (both from the fossa to the head)
        x = n if n @ R_mesh[:, 0] > 0 else -n
        x = x / np.linalg.norm(x)
        y = R_mesh[:, 1] - x * (x @ R_mesh[:, 1])
        y /= np.linalg.norm(y)
        R_rim = np.column_stack([x, y, np.cross(x, y)])
        _RIM_ROTATION = R_mesh.T @ R_rim
    return _RIM_ROTATION


def frame_R(frame: Frame, R_0_GF: np.ndarray) -> np.ndarray:
    """``R_0_GF`` of the state (shipped landmarks) turned into the variant's frame."""
    R = np.asarray(R_0_GF, float)
    if frame.rule == "rim":
        R = R @ rim_rotation()
    if frame.version_deg:
        R = tilt_normal(R, -R[:, 2], frame.version_deg)
    if frame.inclination_deg:
        R = tilt_normal(R, R[:, 1], frame.inclination_deg)
    return R


# --------------------------------------------------------------------------------------------
# compression-limit variants (same protocol as the core's limits: inequalities(maps) -> (G, h))
# --------------------------------------------------------------------------------------------
def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` nearly uniform unit vectors (Fibonacci sphere)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def covering_cosine(D: np.ndarray) -> float:
    """cos of the covering radius of the unit vectors ``D``: every unit vector is within
    arccos(result) of some row.  The farthest points from the set are the circumcentres of its
    spherical Delaunay triangles = the outward normals of its convex-hull facets, which are at
    angle arccos(offset) from their facet's vertices."""
    from scipy.spatial import ConvexHull

    return float(np.min(-ConvexHull(D).equations[:, 3]))


def polygon_max_ratio(ratio_cc: float, ratio_ap: float, sides: int, kind: str) -> float:
    """Largest |shear| / |compression| the GH polygon admits (at its corners)."""
    mu, c, s = ellipse_polygon(ratio_cc, ratio_ap, sides, kind)
    best = 0.0
    for j in range(len(mu)):
        k = (j + 1) % len(mu)
        p = np.linalg.solve(np.array([[c[j], s[j]], [c[k], s[k]]]), [mu[j], mu[k]])
        best = max(best, float(np.hypot(*p)))
    return best


@dataclass(frozen=True)
class JRFMagnitudeLimit:
    """``|F_H/S| <= f_max`` (a second-order cone), as polyhedral rows ``d_k . F <= f_max cos(delta)``
    over Fibonacci directions ``d_k`` whose covering radius is ``delta``: every force meeting the
    rows has ``|F| <= f_max`` (conservative) and every force with ``|F| <= f_max cos(delta)`` meets
    them.  ``cone_half_angle`` (rad): the JRF is known to lie within this angle of the compression
    axis ``-x_GF`` (the GH polygon's largest ratio); directions farther than ``cone_half_angle +
    delta`` from the axis cannot be the nearest direction of such a force and are dropped (the rows
    kept give the same set inside the cone).  ``None``: all directions."""

    f_max: float
    directions: int = 400
    cone_half_angle: float | None = None
    name: str = "gh_jrf_magnitude"

    def geometry(self) -> tuple[np.ndarray, float]:
        """Unit directions (in the fossa frame) and cos(delta)."""
        D = fibonacci_directions(int(self.directions))
        cd = covering_cosine(D)
        if self.cone_half_angle is not None:
            keep = -D[:, 0] >= np.cos(min(np.pi, self.cone_half_angle + np.arccos(cd)) + 1e-9)
            D = D[keep]
        return D, cd

    def inequalities(self, maps) -> tuple[np.ndarray, np.ndarray]:
        P, p0 = jrf_gf_map(maps)  # fossa frame: |F| is frame-independent
        D, cd = self.geometry()
        return D @ P, self.f_max * cd - D @ p0


@dataclass(frozen=True)
class PrintedCompressionLimit:
    """The compression limit as printed in the paper, ``D t - f_max <= 0`` (``F_n <= f_max``).
    Compression is negative in the fossa frame, so inside the GH cone it never binds."""

    f_max: float
    name: str = "gh_compression_printed"

    def inequalities(self, maps) -> tuple[np.ndarray, np.ndarray]:
        P, p0 = jrf_gf_map(maps)
        return P[0][None, :], np.array([self.f_max - p0[0]])


COMPRESSIONS = ("normal", "magnitude", "printed")


@dataclass(frozen=True)
class VariantOptions(WFSOptions):
    """:class:`WFSOptions` whose compression limit is one of :data:`COMPRESSIONS`.

    ``build_lp`` takes its rows from :meth:`limits` only; this override is the study's one hook
    into the core."""

    compression: str = "normal"
    magnitude_directions: int = 400

    def __post_init__(self):
        super().__post_init__()
        if self.compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {self.compression!r}")

    def limits(self) -> list:
        out: list = []
        if self.constraints in ("disloc", "disloc+comp"):
            out.append(GHCone(self.ratio_cc, self.ratio_ap, int(self.sides), self.polygon))
        if self.constraints == "disloc+comp":
            if self.compression == "normal":
                out.append(CompressionLimit(self.f_max))
            elif self.compression == "magnitude":
                alpha = np.arctan(polygon_max_ratio(self.ratio_cc, self.ratio_ap, int(self.sides), self.polygon))
                out.append(JRFMagnitudeLimit(self.f_max, self.magnitude_directions, float(alpha)))
            else:
                out.append(PrintedCompressionLimit(self.f_max))
        return out


# --------------------------------------------------------------------------------------------
# variants and readings
# --------------------------------------------------------------------------------------------
FORCES = ("constant", "hill", "hill_tmin0")
ORIGINS = ("vertex_centroid", "volume_centroid", "zero")
#: readings of Table 2's min / max columns ("directions of the minimal and maximal force of the WFS
#: without GH constraints"); differences are always unconstrained minus constrained
MINMAX_READINGS = {
    "dir": "along the direction of the unconstrained WFS's largest-norm vertex (max) and of its "
    "nearest face's normal (min: its smallest maximal force), ray lengths from zero force (the study's)",
    "dir_origin": "the same two directions, rays from the named rays' origin",
    "vertex": "max as 'dir'; min along the direction of the unconstrained WFS's smallest-norm vertex, from zero force",
    "set": "largest vertex norm of each set (max) and smallest capacity from zero force (min), subtracted",
    "sphere": "largest and smallest difference over the whole sphere of directions from the named rays' origin",
}
WITH_READINGS = ("disloc", "disloc+comp")
#: a vertex counts as dislocating when its ellipse measure exceeds this
SHARE_TESTS = {"strict": STRICT, "1%": 1.01, "2%": LOOSE}


@dataclass(frozen=True)
class Variant:
    hand: str = "mcp3"
    frame: Frame = Frame()
    compression: str = "normal"
    ratio_cc: float = 0.5
    ratio_ap: float = 0.3
    polygon: str = "inscribed"
    sides: int = 16
    forces: str = "constant"
    f_max: float = 1500.0
    hand_shift_mm: float = 0.0

    def __post_init__(self):
        if self.forces not in FORCES:
            raise ValueError(f"forces must be one of {FORCES}, got {self.forces!r}")
        hand_point_xyz(self.hand)
        self.options("disloc+comp", 1.0)  # validates the LP choices

    @property
    def ratios(self) -> str:
        return f"{self.ratio_cc:g}/{self.ratio_ap:g}"

    @property
    def polygon_label(self) -> str:
        return f"{self.polygon[:4]}-{self.sides}"

    @property
    def hand_label(self) -> str:
        return self.hand + (f"{self.hand_shift_mm:+g}mm" if self.hand_shift_mm else "")

    def labels(self) -> dict:
        return {
            "hand": self.hand_label,
            "frame": self.frame.label,
            "compression": self.compression,
            "ratios cc/ap": self.ratios,
            "polygon": self.polygon_label,
            "forces": self.forces,
            "f_max": f"{self.f_max:g}",
        }

    def options(self, constraints: str, tol: float) -> VariantOptions:
        return VariantOptions(
            constraints=constraints,
            ratio_cc=self.ratio_cc,
            ratio_ap=self.ratio_ap,
            sides=self.sides,
            polygon=self.polygon,
            f_max=self.f_max,
            tol=tol,
            compression=self.compression,
        )

    # cache keys: the choices each polytope depends on
    def state_key(self) -> tuple:
        return (self.hand, float(self.hand_shift_mm), self.forces)

    def disloc_key(self) -> tuple:
        return (*self.state_key(), self.frame, self.ratio_cc, self.ratio_ap, self.polygon, int(self.sides))

    def comp_key(self) -> tuple:
        return (*self.disloc_key(), self.compression, float(self.f_max))


@dataclass(frozen=True)
class Reading:
    origin: str = "vertex_centroid"
    minmax: str = "dir"
    with_: str = "disloc"
    share_test: str = "strict"

    def __post_init__(self):
        if (
            self.origin not in ORIGINS
            or self.minmax not in MINMAX_READINGS
            or self.with_ not in WITH_READINGS
            or self.share_test not in SHARE_TESTS
        ):
            raise ValueError(f"invalid reading {self}")

    def labels(self) -> dict:
        return {"origin": self.origin, "min/max": self.minmax, "with": self.with_, "share test": self.share_test}


DEFAULT_VARIANT = Variant()
DEFAULT_READING = Reading()
VARIANT_DIMS = ("hand", "frame", "compression", "ratios cc/ap", "polygon", "forces")
READING_DIMS = ("origin", "min/max", "with", "share test")


@dataclass(frozen=True)
class Grid:
    hands: tuple = ("wrist", "com", "mcp3", "handle")
    frames: tuple = (
        Frame(),
        Frame("rim"),
        Frame(version_deg=10),
        Frame(version_deg=-10),
        Frame(inclination_deg=10),
        Frame(inclination_deg=-10),
    )
    compressions: tuple = COMPRESSIONS
    ratios: tuple = ((0.5, 0.3), (0.3, 0.5))
    polygons: tuple = (("inscribed", 16), ("circumscribed", 16), ("circumscribed", 32))
    forces: tuple = FORCES
    origins: tuple = ORIGINS
    minmax: tuple = tuple(MINMAX_READINGS)
    with_: tuple = WITH_READINGS
    share_tests: tuple = tuple(SHARE_TESTS)

    @classmethod
    def small(cls) -> Grid:
        """Four variants, eight readings (tests, quick looks)."""
        return cls(
            hands=("mcp3",),
            frames=(Frame(),),
            compressions=("normal", "magnitude"),
            ratios=((0.5, 0.3), (0.3, 0.5)),
            polygons=(("inscribed", 16),),
            forces=("constant",),
            origins=("vertex_centroid", "zero"),
            minmax=("dir", "set"),
            with_=("disloc",),
            share_tests=("strict", "2%"),
        )

    def variants(self) -> list[Variant]:
        return [
            Variant(hand=h, frame=fr, compression=c, ratio_cc=r[0], ratio_ap=r[1], polygon=p[0], sides=p[1], forces=f)
            for h, fr, c, r, p, f in itertools.product(
                self.hands, self.frames, self.compressions, self.ratios, self.polygons, self.forces
            )
        ]

    def readings(self) -> list[Reading]:
        return [
            Reading(o, m, w, t)
            for o, m, w, t in itertools.product(self.origins, self.minmax, self.with_, self.share_tests)
        ]

    def describe(self) -> dict:
        return {
            "hand": list(self.hands),
            "frame": [f.label for f in self.frames],
            "compression": list(self.compressions),
            "ratios cc/ap": [f"{a:g}/{b:g}" for a, b in self.ratios],
            "polygon": [f"{k[:4]}-{n}" for k, n in self.polygons],
            "forces": list(self.forces),
            "origin": list(self.origins),
            "min/max": list(self.minmax),
            "with": list(self.with_),
            "share test": list(self.share_tests),
        }
