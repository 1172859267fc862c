# The arm's force capacity at the hand for one joint state: the compact answer for controllers.
# One message per input stamp on ~/capacity, whatever the status, published as soon as the exact
# capacities of that stamp are computed (before its polytope).  The full polytope (vertices,
# triangles, per-vertex GH JRF) is wfs_msgs/WrenchFeasibleSet on ~/wfs, for the same stamp, after.
#
# Units: SI (N, m, s).  Frames: every vector and point is in the output frame, header.frame_id:
# the robot's frame when the node's parameter base_frame is set (the thorax pose in it from
# thorax_pose or thorax_pose_topic), else the thorax-fixed model world frame (REP-103: x
# anterior, y left, z up, origin at the right sternoclavicular joint centre).  In the output frame:
# hand_position (a point), directions, gh_jrf and the face normals of face_planes (their offsets are
# the same in every frame: forces are free vectors).  named_directions are the subject's own
# (front = anterior of the thorax, left = the subject's left, ...) whatever the output frame, so
# named_capacities do not depend on it.
#
# Exact and approximate numbers: named_capacities, capacities, gh_jrf, utilization and
# force_margin are exact at this answer's posture (one LP each, optimal within tolerance) when
# capacities_exact is true.  face_planes is the newest polytope finished when the answer left:
# that of the input stamped polytope_stamp (the previous input's, or an older one's, when this
# stamp's polytope was still being refined), an inner approximation within tolerance_reached N of
# the exact set at that posture.  Capacity along any other direction u (unit) from it: the
# largest lam with n_i . (lam u) <= offset_i for every face i, i.e. min over faces with n_i . u > 0
# of offset_i / (n_i . u) (python: wfs_ros.capacity.capacity_along(msg, u), which gives the exact
# value along the configured directions).

# stamp    = the sensor_msgs/JointState stamp this answers (not the compute time);
# frame_id = the output frame (base_frame, else the model world frame).
std_msgs/Header header

# ---- status: the codes of wfs_msgs/WrenchFeasibleSet ------------------------------------------
uint8 STATUS_OK=0             # converged to the requested tolerance
uint8 STATUS_ITERATION_CAP=1  # valid inner polytope, tolerance not reached (see tolerance_reached)
uint8 STATUS_GH_INFEASIBLE=2  # no muscle tension meets the GH constraints: empty set
uint8 STATUS_SOLVER_FAILURE=3 # the LP solver failed
uint8 STATUS_INPUT_REJECTED=4 # the joint state was rejected (reason in status_text)
uint8 STATUS_INPUT_CLAMPED=5  # coordinates were out of range: computed at the clamped posture
uint8 STATUS_INFEASIBLE=6     # no muscle tension meets equilibrium and bounds: empty set
uint8 STATUS_DEGENERATE=7     # the feasible forces span fewer than 3 dimensions
uint8 STATUS_SUPERSEDED=8     # not computed: a newer joint state arrived first
uint8 STATUS_STAMP_DROPPED=9  # not computed: stamp older than an already accepted one
uint8 STATUS_INTERNAL_ERROR=10 # not computed: unexpected error in the node (status_text, log)
uint8 STATUS_POSE_STALE=11     # not computed: no thorax pose within pose_timeout at or before the stamp
uint8 STATUS_POSE_INVALID=12   # not computed: the thorax pose for the stamp is invalid (reason in status_text)
uint8 STATUS_INPUT_STALE=13    # no joint state for longer than the node's input_timeout: not an answer to an
                               # input (header.stamp: the node clock; input_age: since the newest input's stamp)
# Only STATUS_OK, STATUS_ITERATION_CAP and STATUS_INPUT_CLAMPED carry a capacity; every other
# status has NaN capacities, a NaN gh_jrf and empty face_planes.  A computed answer has STATUS_OK
# (or STATUS_INPUT_CLAMPED) whatever its polytope's state: polytope_status says that.
uint8 status
string status_text

bool capacities_exact         # true: the capacities and the force fields are exact at this posture
float64 compute_time          # s, wall-clock time of this answer's computation (NaN when not computed)
bool warm_start               # true if the capacities' LPs started from the previous cycle's bases

# ---- how fresh and plausible the input is ------------------------------------------------------
float64 input_age             # s, node clock when the answer left minus its input's stamp (inf: no input yet)
float64 joint_speed           # rad/s, largest joint speed from the previous computed input (NaN: unknown)
bool joint_speed_implausible  # joint_speed above the node's max_joint_speed (a glitch or a gap: no arm moves so fast)

# ---- the polytope of face_planes ------------------------------------------------------------
builtin_interfaces/Time polytope_stamp  # the input stamp it was computed for (zero: no polytope yet)
uint8 polytope_status         # STATUS_OK: within the node's tolerance; STATUS_ITERATION_CAP: cut, or none
float64 tolerance_reached     # N, largest remaining gap between that inner polytope and the exact set

geometry_msgs/Point hand_position   # m, hand point, output frame

string[] named_directions     # "front", "back", "up", "down", "left", "right": the subject's (thorax) directions
float64[] named_capacities    # N, max force along each of named_directions
float64[] directions          # unit, 3 per direction: the configured output directions, output frame
float64[] capacities          # N, max force along each of directions

# GH joint reaction force F_H/S (N) of the muscle tensions of the capacity along the first
# configured direction (the shoulder load of the strongest push that way; "front" when no direction
# is configured), output frame.
geometry_msgs/Vector3 gh_jrf

# The inner polytope (of polytope_stamp) as half-spaces {F : n . F <= offset}: 4 numbers per face
# (n_x, n_y, n_z unit outward in the output frame, offset N).
float64[] face_planes

# ---- the measured hand force (parameter hand_wrench_topic; all NaN when it is '' or no force) ----
# The geometry_msgs/WrenchStamped nearest in time to the joint state's stamp (within
# hand_wrench_tolerance s): the force the hand applies, as the polytope's forces.  A number is
# given only when it is right; otherwise NaN, and force_status_text says why (no matching wrench,
# NaN/inf force, stamp from the future, unknown frame_id, a force no muscle tensions produce, ...).
float64[3] applied_force          # N, the force used, in the frame of header.frame_id
float64 utilization               # |F| / exact capacity along F's direction (1 = on the feasible set's boundary)
float64 force_margin              # N, exact capacity along F's direction minus |F|: negative = beyond it
# From the minimum-effort muscle tensions producing F under the node's constraint mode
# (min sum (t_i / t_max_i)^2); NaN when no tensions produce F:
float64[3] gh_jrf_at_force        # N, GH joint reaction F_H/S in the glenoid-fossa frame (F_n, F_y, F_z)
float64 gh_ellipse_measure_at_force  # 1 = on the non-dislocation ellipse, < 1 inside it
float64 gh_compression_at_force   # N, compression magnitude -F_n (positive: the head presses into the fossa)
float64 max_activation            # largest t_i / t_max_i
string force_status_text          # '' when the analysis is off; else "ok" or the reason for NaN fields

# ---- muscle fatigue (parameter fatigue; empty, '' and NaN when it is off) ----------------------
# With fatigue on, named_capacities and capacities are the fatigued ones (every muscle's active
# force scaled by its residual capacity, 3CC-r model driven by the minimum-effort tensions of the
# measured hand force, recovering at rest; docs/fatigue.md).
float64[] fresh_named_capacities  # N, the fresh (unfatigued) capacity along each of named_directions
string most_fatigued_group        # "shoulder", "elbow" or "wrist": the lowest residual capacity
float64 most_fatigued_residual    # its residual capacity: fraction of its fresh active force left
float64 endurance_time            # s, how much longer the current hand force can be held (inf: indefinitely)
