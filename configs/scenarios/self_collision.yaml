# self_collision (paper Sec. IV, "self-collision avoidance" as a hard constraint): a hand task
# pulls the right wrist to a goal scripted INSIDE the torso; the velocity dampers on the listed
# body pairs (robot config self_collision_pairs) stop the arm at the safety distance; the QP then
# twists the torso (the waist joints) out of the hand's way, as a whole-body controller may: the
# goal is a world point, and no task holds the chest.
# The hand task here uses the model's forward kinematics (no camera needed).
scenario: self_collision
duration_s: 7.0
hand:
  enabled: true
  pose_source: model
  gaze_on_hand: false
  goals:
    - {t_s: 0.5, position_m: [0.10, -0.02, 1.05], rpy_rad: [-2.886, -1.354, 2.726]}
    - {t_s: 3.0, position_m: [0.05, -0.10, 0.80], rpy_rad: [-2.886, -1.354, 2.726]}
