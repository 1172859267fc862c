# Glenoid-fossa landmarks gf1, gf2, gf3 of the paper's eq. (gh_frame), used by every backend.
#
# Frame: SCAPULA-BODY coordinates of the OpenSim-convention scapula frame, metres.
#   MoBL-ARMS body "scapula" and MyoArm body "scapula_r" are the same frame: both hang from
#   "clavphant" through the "acromioclavicular" joint with zero offsets, and both place the GH
#   centre (origin of scapphant / scapphant_r) at (-0.00955, -0.034, 0.009) in this frame.
#   At the neutral posture this frame is parallel to the thorax: x anterior, y up, z right.
#
# How the points were chosen (reproducible: wfs_ros.models.landmarks.derive_myoarm_landmarks;
# tests/test_myoarm.py checks that this file matches the derivation):
#   1. MyoArm (myo-sim 0.2.4) scapula_r mesh, 770 vertices, brought to scapula_r body
#      coordinates with the geom pose; area-weighted vertex normals from the mesh faces.
#   2. c = GH centre = (-0.00955, -0.034, 0.009).
#   3. candidates: vertices with |v - c| < 45 mm whose normal faces c (cos >= 0.5).
#   4. seed: nearest candidate to c among those medial of c (direction from c with -z > 0.5;
#      this excludes the acromion undersurface above the head); vertex 621, 31.0 mm from c.
#   5. rim: the edge-connected region of candidates grown from the seed = 28 vertices forming
#      the glenoid rim ring (the decimated mesh spans the flat fossa with rim-to-rim triangles).
#   6. least-squares plane of the rim: centroid (-0.02812, -0.03403, -0.01552), normal toward c
#      n = (0.48282, -0.07069, 0.87286); c lies 30.4 mm from the plane.  In-plane "up" u =
#      projection of +y; in-plane "anterior" a = u x n.
#   7. gf3 = rim vertex with minimum u            (inferior rim, vertex 608)
#      gf1 = rim vertex with maximum (u - a)      (postero-superior rim, vertex 575)
#      gf2 = rim vertex with maximum (u + a)      (antero-superior rim, vertex 655)
#
# Resulting frame (base.glenoid_frame; scapula-body coordinates at any posture):
#   x_GF = ( 0.43464, -0.03019,  0.90010)  fossa -> humeral head (lateral, 25.8 deg anterior of
#          pure lateral, 1.7 deg below horizontal; 3.9 deg from the rim-plane normal n)
#   y_GF = ( 0.18255,  0.98164, -0.05523)  cranial
#   z_GF = (-0.88191,  0.18832,  0.43217)  = x_GF x y_GF (mostly posterior)
#   The force of the humerus on the scapula (pressing into the fossa) has x_GF < 0.
landmarks:
  gf1: [-0.034149, -0.024366, -0.011879]
  gf2: [-0.013635, -0.025119, -0.021810]
  gf3: [-0.029275, -0.053689, -0.015216]
