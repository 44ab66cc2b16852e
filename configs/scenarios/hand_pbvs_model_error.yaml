# hand_pbvs_model_error (paper IV-B, Fig. 4 style): PBVS brings the right wrist to a goal frame
# that is moved 3 times after the first convergence. The controller's model has a 0.5 rad offset
# on the right shoulder pitch: its Jacobians are wrong, but the error comes from the image (the
# hand's marker dots, cv2.solvePnP), so the real hand still converges. The gaze keeps the hand
# centred. `--set hand.pose_source=model` gives the open-loop reach with the wrong model.
scenario: hand_pbvs_model_error
duration_s: 16.0
sim:                       # position-controlled, as HRP-4 in the paper: with a torque interface the
  command: position        # 0.5 rad model error would also corrupt the gravity compensation
  physics_substeps: 5      # the joint servos need 1 ms physics
  solver_iterations: 10    # enough at 1 ms steps (soles flat within 0.6 mrad); 30 cost ~20 % of the RTF
camera:
  enabled: true
gaze:
  enabled: true
  weight: 30.0
hand:
  enabled: true
  goals:                   # world frame; the orientation: forearm forward, back of the hand up
    - {t_s: 0.0, position_m: [0.38, -0.25, 1.00], rpy_rad: [-2.886, -1.354, 2.726]}
    - {t_s: 4.0, position_m: [0.40, -0.18, 1.06], rpy_rad: [-2.886, -1.354, 2.726]}
    - {t_s: 8.0, position_m: [0.34, -0.28, 0.96], rpy_rad: [2.682, -1.356, -2.757]}
    - {t_s: 12.0, position_m: [0.38, -0.22, 1.02], rpy_rad: [-2.886, -1.354, 2.726]}
model_error:
  enabled: true
initial_posture:           # the arm raised into the camera's view, head turned toward it
  - {joint: R_SHOULDER_P, angle_rad: -0.30}
  - {joint: R_SHOULDER_R, angle_rad: -0.02}
  - {joint: R_ELBOW_P, angle_rad: -1.12}
  - {joint: R_ELBOW_Y, angle_rad: 0.94}
  - {joint: R_WRIST_R, angle_rad: -0.23}
  - {joint: R_WRIST_Y, angle_rad: -0.88}
  - {joint: NECK_Y, angle_rad: -0.35}
  - {joint: NECK_P, angle_rad: 0.5}
