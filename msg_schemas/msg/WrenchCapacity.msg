# The arm's force capacity at the hand for one joint state: the compact answer for controllers.
# One message per input stamp on ~/capacity, whatever the status.  The full polytope (vertices,
# triangles, per-vertex GH JRF) is wfs_msgs/WrenchFeasibleSet on ~/wfs.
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
# Capacity along any direction u (unit): the largest lam with n_i . (lam u) <= offset_i for every
# face i, i.e. min over faces with n_i . u > 0 of offset_i / (n_i . u)
# (python: wfs_ros.capacity.capacity_along(msg, u)).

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
# Only STATUS_OK, STATUS_ITERATION_CAP and STATUS_INPUT_CLAMPED carry a capacity; every other
# status has NaN capacities, a NaN gh_jrf and empty face_planes.
uint8 status
string status_text

float64 tolerance_reached     # N, largest remaining gap between the inner polytope and the exact set
float64 compute_time          # s, wall-clock time of the computation (NaN when not computed)
bool warm_start               # true if seeded from the previous cycle

geometry_msgs/Point hand_position   # m, hand point, output frame

string[] named_directions     # "front", "back", "up", "down", "left", "right": the subject's (thorax) directions
float64[] named_capacities    # N, max force along each of named_directions
float64[] directions          # unit, 3 per direction: the configured output directions, output frame
float64[] capacities          # N, max force along each of directions

# GH joint reaction force F_H/S (N) for the tensions of the polytope vertex that maximises the
# first configured direction (the shoulder load of the strongest push that way), output frame.
geometry_msgs/Vector3 gh_jrf

# The inner polytope as half-spaces {F : n . F <= offset}: 4 numbers per face
# (n_x, n_y, n_z unit outward in the output frame, offset N).
float64[] face_planes

# ---- the measured hand force (parameter hand_wrench_topic; all NaN when it is '' or no force) ----
# The geometry_msgs/WrenchStamped nearest in time to the joint state's stamp (within
# hand_wrench_tolerance s): the force the hand applies, as the polytope's forces.  A number is
# given only when it is right; otherwise NaN, and force_status_text says why (no matching wrench,
# NaN/inf force, stamp from the future, unknown frame_id, a force no muscle tensions produce, ...).
float64[3] applied_force          # N, the force used, in the frame of header.frame_id
float64 utilization               # |F| / capacity along F's direction (1 = on the polytope's boundary)
float64 force_margin              # N, min over faces of (offset - n . F): negative = outside the polytope
# From the minimum-effort muscle tensions producing F under the node's constraint mode
# (min sum (t_i / t_max_i)^2); NaN when no tensions produce F:
float64[3] gh_jrf_at_force        # N, GH joint reaction F_H/S in the glenoid-fossa frame (F_n, F_y, F_z)
float64 gh_ellipse_measure_at_force  # 1 = on the non-dislocation ellipse, < 1 inside it
float64 gh_compression_at_force   # N, compression magnitude -F_n (positive: the head presses into the fossa)
float64 max_activation            # largest t_i / t_max_i
string force_status_text          # '' when the analysis is off; else "ok" or the reason for NaN fields
