# The paper's own numbers, each with where it is printed.  These are the ONLY typed-in numbers of
# the study (wfs_ros/study): everything else is computed by the capacity core.
#
# Paper: N. Rezzoug, A. Skuric, V. Padois, D. Daney, "Simulation Study of the Upper-limb Wrench
# Feasible Set with Glenohumeral Joint Constraints" (/work/shared/paper/000_a0b60a43ae2ec9c0.txt).
# Model used by the paper: MoBL-ARMS (Saul et al. 2015), 7 dof, 50 muscles, OpenSim/Matlab.
source: "Rezzoug, Skuric, Padois, Daney - Simulation Study of the Upper-limb WFS with GH Joint Constraints"

settings:
  ref: "Methods, Sec. Implementation details"
  ratio_cc: 0.5        # shear/compression ratio, cranial-caudal
  ratio_ap: 0.3        # shear/compression ratio, anterior-posterior
  f_max: 1500.0        # N, maximum GH compression
  dof: 7
  muscles: 50

table1:
  ref: "Table 1 (tab:mod_joint_angles)"
  columns: [EL, SE, SR, EF]   # degrees: elevation plane, shoulder elevation, shoulder rotation, elbow flexion
  rows:
    posture1: [10, 20, 0, 70]
    posture2: [0, 70, -30, 90]
    posture3: [0, 90, -90, 90]
  other_coordinates_deg: {pro_sup: 0, deviation: 0, flexion: 0}  # Results, first paragraph

table2:
  ref: "Table 2 (tab:diff_force_constraints)"
  unit: N
  columns: [min, max, front, back, up, down, right, left]
  rows:
    posture1:
      disloc:      [0, 0, 0, 0, 0, 0, 0, 4]
      disloc+comp: [9, 66, 55, 3, 28, 0, 10, 20]
    posture2:
      disloc:      [1, 0, 22, 2, 0, 13, 1, 46]
      disloc+comp: [2, 45, 124, 8, 1, 45, 2, 99]
    posture3:
      disloc:      [0, 7, 48, 0, -2, 0, 3, -1]
      disloc+comp: [1, 41, 66, 2, 7, 24, 7, 2]

max_force_reduction:
  ref: "Results, Sec. Effect of GH joint constraints on the WFS, 2nd sentence"
  unit: N
  note: "posture 3 reads 71 N in the text but 41 N in Table 2 (max column, both constraints ON)"
  values: {posture1: 66, posture2: 45, posture3: 71}

main_reductions:
  ref: "Results, Sec. Effect of GH joint constraints on the WFS (both constraints ON)"
  unit: N
  values:
    posture1: {front: 55, up: 28, left: 20}
    posture2: {front: 124, left: 99, down: 45}
    posture3: {front: 66, down: 24}

dislocating_vertices_percent:
  ref: "Results, Sec. GH constraints satisfaction, 2nd and 3rd sentences"
  without_constraints: {posture1: 61, posture2: 55, posture3: 76}
  with_constraints: {posture1: 5, posture2: 2, posture3: 3}

jrf_direction_without_constraints:
  ref: "Results, Sec. GH constraints satisfaction (Fig. 7); Discussion, Muscle coordination"
  values: {posture1: superior, posture2: anterior, posture3: anterior-inferior}

pecm_decrease:
  ref: "Discussion, Sec. Muscle coordination (WFS with non-dislocation constraints vs dislocating vertices of the unconstrained WFS, compression constraint off)"
  newton: {posture1: 216, posture2: 575, posture3: 746}
  percent: {posture1: 27, posture2: 54, posture3: 77}

claims:
  ref: "Introduction, list of points P1-P4"
  P1: "the decrease of the range of maximal achievable forces"
  P2: "the orientation of the GH JRF toward the middle of the glenoid fossa"
  P3: "the decrease of the amplitude of the GH JRF compression"
  P4: "the modification of the muscle force coordination pattern: more rotator cuff and biceps, less deltoids and pectoralis major"
