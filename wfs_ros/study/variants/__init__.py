"""Reproduction forensics: the modelling choices the paper leaves open, as a grid of variants,
each scored against every number the paper reports.

A row of the ranking is a :class:`Variant` (choices that change the polytopes) read with a
:class:`Reading` (choices that only change how the paper's numbers are read off them):

* ``hand``: point of the hand where F acts, in the hand frame (MoBL-ARMS ``hand`` == MyoArm
  ``capitate_r``), optionally moved along the hand's long axis (``hand_shift_mm``);
* ``frame``: glenoid-fossa frame: landmark rule (``mesh``: the shipped landmarks; ``rim``: normal
  of the fossa rim's least-squares plane) and tilts of the normal (:class:`Frame`);
* ``compression``: ``normal``: ``-F_n <= f_max`` (the core's); ``magnitude``: ``|F_H/S| <= f_max``
  (:class:`JRFMagnitudeLimit`); ``printed``: ``F_n <= f_max``, the inequality as the paper prints it;
* ``ratio_cc``, ``ratio_ap``: admissible shear/compression ratios along y_GF (cranial-caudal), z_GF;
* ``polygon``, ``sides``: the cone's polygon, inscribed in or circumscribed about the ellipse;
* ``forces``: ``constant`` (0, F0), ``hill`` (passive, active + passive), ``hill_tmin0`` (0, hill max);
* ``f_max`` (N);

and the readings:

* ``origin``: where the named rays start: the constrained WFS's ``vertex_centroid`` (the study's),
  its ``volume_centroid``, or ``zero`` hand force;
* ``minmax``: reading of Table 2's min / max columns (:data:`MINMAX_READINGS`);
* ``with_``: polytope whose vertices give the "with constraints" dislocating share;
* ``share_test``: ellipse-measure threshold above which a vertex dislocates (:data:`SHARE_TESTS`).

Every polytope is computed once (cache keyed on the choices it depends on) and every model
state once per (hand point, posture); tilts and the force variants are applied to the states.
Shares use the LP tensions of the vertices (the minimum-effort QPs of the study are too slow
for a grid; the study measured < 0.5 % of vertices changing status between the two).
"""

from __future__ import annotations

from .choices import (  # noqa: F401 - re-exported: the package's API
    COMPRESSIONS,
    DEFAULT_READING,
    DEFAULT_VARIANT,
    FORCES,
    FRAME_RULES,
    HAND_AXIS,
    HAND_FRAME_BODY,
    HAND_POINTS,
    MINMAX_READINGS,
    MODES,
    ORIGINS,
    POSTURES,
    READING_DIMS,
    SHARE_TESTS,
    VARIANT_DIMS,
    WITH_READINGS,
    Frame,
    Grid,
    JRFMagnitudeLimit,
    PrintedCompressionLimit,
    Reading,
    Variant,
    VariantOptions,
    covering_cosine,
    fibonacci_directions,
    frame_R,
    hand_point_xyz,
    polygon_max_ratio,
    rim_rotation,
    tilt_normal,
)
from .runner import (  # noqa: F401 - re-exported: the package's API
    GridResult,
    VariantRunner,
    dislocating_share,
    magnitude_limit_summary,
    marginals,
    number_summary,
    read_pair,
    run_grid,
    volume_centroid,
)
from .scoring import (  # noqa: F401 - re-exported: the package's API
    GROUPS,
    N_NUMBERS,
    N_T2,
    SCORE_KEYS,
    flatten,
    number_names,
    paper_tables,
    score_tables,
    score_vectors,
    unflatten,
)
