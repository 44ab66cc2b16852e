# gaze_occlusion (paper IV-A, Fig. 1-2): IBVS on the red target; a wall to the robot's left,
# whose edge closest to the robot is sampled with point features, must stay out of the image.
# The target first moves to the robot's right, then to its left beyond the wall's edge: the
# robot leans forward (torso and legs) to keep it centred without the wall in view.
scenario: gaze_occlusion
duration_s: 12.0
camera:
  enabled: true
target:
  enabled: true
  moves:                   # smooth, as a hand drags the marker
    - {t_s: 1.0, position_m: [1.14, -0.40, 0.88], duration_s: 1.5}
    - {t_s: 5.0, position_m: [1.30, 1.00, 0.90], duration_s: 2.5}
gaze:
  enabled: true
wall:
  enabled: true
  edge_start_m: [0.35, 0.45, 0.6]   # the part of the edge the camera can see from here
  edge_end_m: [0.35, 0.45, 1.8]
occlusion:
  enabled: true
