# Upper-limb Wrench Feasible Set (force part, 3-D) at one posture, optionally with the
# glenohumeral (GH) non-dislocation / compression-limit constraints: the full polytope.
# wfs_msgs/WrenchCapacity carries the compact part a controller needs (same status codes).
#
# Arrays of vectors are flat: 3 numbers per vector (4 per face plane), row after row.
# Units: SI (N, m, s, rad).  Frames: every vector and point is in the output frame,
# header.frame_id, unless a field says otherwise: the robot's frame when the node's parameter
# base_frame is set, else the thorax-fixed model world frame (REP-103: x anterior, y left, z up,
# origin at the right sternoclavicular joint centre).  In the output frame: hand_position,
# vertices, the face normals (offsets are frame-independent: forces are free vectors) and
# directions; in the glenoid-fossa frame: jrf_gf.  named_directions are the subject's (thorax) own.

# stamp    = the sensor_msgs/JointState stamp this set answers (not the compute time);
# frame_id = the output frame (base_frame, else the thorax-fixed model world frame).
std_msgs/Header header

# ---- status -------------------------------------------------------------------------------
uint8 STATUS_OK=0             # converged to the requested tolerance
uint8 STATUS_ITERATION_CAP=1  # polytope valid but the tolerance was not reached (LP budget hit)
uint8 STATUS_GH_INFEASIBLE=2  # no muscle tension meets the GH constraints: empty set, no vertices
uint8 STATUS_SOLVER_FAILURE=3 # the LP solver failed; geometry fields are not meaningful
uint8 STATUS_INPUT_REJECTED=4 # the joint state was rejected (missing/non-finite coordinates)
uint8 STATUS_INPUT_CLAMPED=5  # coordinates were out of range: set computed at the clamped posture
uint8 STATUS_INFEASIBLE=6      # no muscle tension meets equilibrium and bounds: empty set, no vertices
uint8 STATUS_DEGENERATE=7     # the feasible forces span fewer than 3 dimensions: no polytope
uint8 STATUS_SUPERSEDED=8     # not computed: a newer joint state arrived before this one was processed
uint8 STATUS_STAMP_DROPPED=9  # not computed: stamp older than an already accepted one (out of order)
uint8 STATUS_INTERNAL_ERROR=10 # not computed: unexpected error in the node (see status_text and the log)
uint8 STATUS_POSE_STALE=11     # not computed: no thorax pose within pose_timeout at or before the stamp
uint8 STATUS_POSE_INVALID=12   # not computed: the thorax pose for the stamp is invalid (reason in status_text)
uint8 STATUS_INPUT_STALE=13    # (on wfs_msgs/WrenchCapacity only) no joint state for longer than input_timeout
# Only STATUS_OK, STATUS_ITERATION_CAP and STATUS_INPUT_CLAMPED carry a polytope; every other
# status has empty geometry and NaN capacities.
uint8 status                  # one of the STATUS_* codes above
string status_text            # human-readable detail of status

# ---- posture and model --------------------------------------------------------------------
string model                  # arm model / backend name
string[] coordinate_names     # the 7 independent coordinates, same order as coordinates
float64[] coordinates         # rad, the posture actually used (after clamping, if any)

# ---- configuration ------------------------------------------------------------------------
string constraints            # GH constraint mode: "none" | "disloc" | "disloc+comp"
float64 f_max                 # N, maximum allowed GH compression (used with "disloc+comp")
float64 tolerance             # N, the polytope's tolerance: tol, or max(tol, tol_relative x largest named capacity)
float64 tolerance_reached     # N, largest remaining distance between inner and outer bound
uint32 lp_count               # number of linear programs solved for this set
float64 compute_time          # s, wall-clock time of the computation
bool warm_start               # true if seeded from the previous set

# ---- geometry -----------------------------------------------------------------------------
geometry_msgs/Point hand_position   # m, hand point, output frame

# The polytope lives in force space: a vertex is a force vector F at the hand (N), output
# frame, not a position.
float64[] vertices                  # N, 3 per vertex (x, y, z)
uint32[] triangles                  # indices into the vertices, 3 per face, counter-clockwise
                                    # seen from outside (outward normal)
float64[] face_planes               # 4 per triangle: n_x, n_y, n_z (unit, outward), offset (N);
                                    # the set is {F : n . F <= offset}

# ---- GH joint reaction force, one entry per vertex ----------------------------------------
# JRF of the humeral head on the glenoid fossa (F_H/S) for the tensions producing each vertex,
# in the glenoid-fossa frame: x_GF = normal of the fossa (compression component, negative when
# the head presses on the fossa), y_GF and z_GF in the fossa plane (shear components).  N,
# 3 per vertex (x_GF, y_GF, z_GF).
float64[] jrf_gf
float64[] shear_compression_ratio   # per vertex: |shear| / |compression| = sqrt(y^2+z^2)/|x| of jrf_gf

# ---- capacities along directions ----------------------------------------------------------
float64[] directions                # unit, 3 per direction: the configured output directions, output frame
float64[] capacities                # N, max force magnitude along each of directions
string[] named_directions           # "front", "back", "up", "down", "left", "right": the subject's (thorax) directions
float64[] named_capacities          # N, max force along each of named_directions
