# vsdemo run configuration: every field, with its default. Scenario files in scenarios/
# override some of these; `--set a.b=value` overrides any. Units are SI unless named.
scenario: stand            # name of the scenario (see `python app.py --list-scenarios`)
robot: jvrc1               # robot config in configs/robots/
duration_s: 10.0           # simulated time of a headless run [s]
seed: 0                    # seeds every random choice (the image's pixel noise)

sim:
  dt_control_s: 0.005      # control period [s] (the paper: 5 ms on HRP-4)
  physics_substeps: 1      # physics steps per control period (physics dt = dt_control_s / this)
  command: torque          # torque: QP torques | position: integrated q̈ tracked by joint servos
  ground_friction: 1.0     # Coulomb friction of soles and ground in the simulator
  solver_iterations: 30    # PyBullet constraint solver iterations per physics step (10 left a sole rolled 26 mrad)
  fall_base_height_band_m: [0.5, 1.2]  # the robot has fallen when its base leaves this band [m]
  fall_max_tilt_rad: 0.6   # ... or its base tilts more than this from upright [rad]

controller:
  solver: daqp             # daqp (exact dual active-set) | osqp (ADMM, warm-started)
  osqp_eps: 1.0e-6         # OSQP absolute and relative tolerance (1e-5 left q̈ off by up to 0.2)
  osqp_force_scale_N: 100.0  # OSQP solves for f / this, so forces and q̈ have similar size
  # Tracking tasks (eq. 12): kp = stiffness k [1/s²], damping_ratio ζ (b = 2 ζ √k), weight w
  # (also for gaze and hand below; at most k 1e5, ζ 100, w 1e6: beyond any task's use).
  # Weights ordered as the pseudo-hierarchy of eq. 33 (CoM >> base orientation >> posture; the
  # inequality of eq. 33 on the weighted costs is not checked).
  com:
    kp: 20.0
    damping_ratio: 1.0
    weight: 1000.0
  base_orientation:
    kp: 20.0
    damping_ratio: 1.0
    weight: 300.0
  posture:
    kp: 10.0
    damping_ratio: 1.0
    weight: 0.1
  contacts:
    friction_coefficient: 0.5        # μ of the linearized cones (below the simulator's, for margin)
    min_normal_force_N: 1.0          # per sole corner: unilateral, and keeps every corner loaded
    foot_acceleration_damping: 20.0  # contacting feet: J q̈ + J̇q̇ = −k J q̇ [1/s]
    force_regularization_weight: 1.0e-7  # pulls forces toward an even share of the weight; tiny, or
                                     # it trades posture for evenness (eq. 33: lowest priority)
  joint_limits:
    interactive_fraction: 0.1        # d_i, this fraction of the range from a limit (the damper
                                     # acts from 2 d_i − d_s: constraints.base.damper_reach)...
    safety_fraction: 0.01            # ... and stops the joint this fraction from it (d_s)
    damper_gain_rad_s: 0.5           # ξ: velocity allowed toward the limit at the interactive distance
    enabled_torque_limits: true      # |M q̈ + h − Jcᵀf| ≤ τ_max on every joint
  self_collision:                     # velocity dampers on distances of robot config pairs
    enabled: true                    # hard rows (no slack): the arm stops, the torso may move
    safety_distance_m: 0.02          # d_s
    interactive_distance_m: 0.06     # d_i (the rows act from 2 d_i − d_s = 0.10 m)
    damper_gain_m_s: 0.2             # ξ: approach speed allowed at d_i
  acceleration_regularization: 1.0e-4  # w/2 ‖q̈‖²: strict convexity
  fallback_damping: 10.0             # failed solve: q̈ = −this · q̇ on the joints [1/s]

push:
  enabled: false           # apply one push on the torso
  time_s: 2.0              # when [s]
  duration_s: 0.2          # for how long [s]
  force_N: [0.0, 60.0, 0.0]  # world frame [N]

camera:                    # the robot's head camera (robot config: camera_frame), PyBullet CPU renderer
  enabled: false           # (the visual tasks and constraints need it)
  width_px: 320            # image size [px] (render cost grows with the filled pixels)
  height_px: 240
  rate_hz: 30.0            # frames per second, taken at control ticks (at most one a tick)
  shadows: false           # shadows cost ~+60 % render time
  pipeline: serial         # serial: rendered in the control loop, used in the same tick |
                           # lockstep: rendered by a second process in parallel, frame k used when
                           # frame k+1 is taken (a fixed one-frame latency, still deterministic)

vision:
  pixel_noise_std_px: 0.1  # Gaussian noise added to each detected image point [px] (seeded)
  hold: predict            # between frames: predict the point with the camera's own motion | zoh

target:                    # the red sphere the gaze follows (the paper's interactive marker)
  enabled: false
  radius_m: 0.05           # [m] (its depth is read at the blob's centre: the sphere's front)
  start_m: [1.12, -0.03, 0.82]   # on the camera's optical axis, 1.2 m away, in half-sitting
  moves: []                # [{t_s, position_m: [x, y, z], duration_s}], duration 0 = a step
  hidden_intervals_s: []   # [[start, end], ...]: the target is hidden (moved out of sight)

gaze:                      # IBVS image-point task (eq. 14) on the target, camera body
  enabled: false
  kp: 20.0                 # eq. 12 on the image error e = s − s*
  damping_ratio: 1.0
  weight: 100.0            # below the CoM task, above posture (eq. 33)
  desired_px: null         # [u, v] desired image point [px]; null = image centre
  use_Le_dot: true         # include the L̇e Jp q̇ drift term (eq. 14)
  fade_s: 0.2              # fade out/in time when the target is lost/found [s]
  converged_below: 0.01    # ‖e‖∞ in normalized units counted as converged (metrics)

hand:                      # PBVS pose task (eq. 14, features eq. 20-22 + theta-u) on a wrist
  enabled: false
  hand: right_hand         # robot config hands.<name>; its marker (markers.<name>) gives its pose
  kp: 10.0                 # eq. 12 on the pose error e = [ᵈt_p; θu]
  damping_ratio: 1.0
  weight: 100.0            # same level as the gaze (eq. 33: CoM > visual tasks > posture)
  max_pull_m_s2: 2.0       # the spring of eq. 12 pulls with at most these (kp·e capped), so a far
  max_pull_rad_s2: 5.0     # goal is approached at ~2/b (b = 2 ζ √k: 0.32 m/s at k 10; uncapped, a
                           # goal 1 m off flung the free arm to 9 rad/s and the robot fell);
                           # hand_pbvs_model_error's goal moves stay below the caps
  use_Le_dot: true         # include the L̇e Jp q̇ drift term (eq. 14)
  fade_s: 0.2              # fade out/in time when the marker is lost/found [s]
  pose_source: vision      # vision: marker dots + cv2.solvePnP (closed loop) | model: forward
                           # kinematics of the controller's model (open loop, for comparison)
  goals: []                # [{t_s, position_m: [x, y, z], rpy_rad: [r, p, y]}]: goal frame moves
  converged_below_m: 0.01  # position error counted as converged (metrics)
  converged_below_rad: 0.03  # orientation error counted as converged (metrics)
  gaze_on_hand: true       # if gaze.enabled, it centres the wrist (the hand frame's origin, eye-to-hand), not the target

model_error:               # paper IV-B: a joint offset in the controller's model only
  enabled: false
  joint: R_SHOULDER_P      # a joint of the robot (its encoder reads off by the offset)
  offset_rad: 0.5          # model angle − true angle [rad]

initial_posture: []        # [{joint, angle_rad}]: replaces half-sitting angles (start and posture ref)

# Visibility inequalities (Sec. III, eq. 25-31): bounds are the image border; margins in pixels.
# ξ, ξ_off are displacements per control step in normalized image units: a feature may keep
# approaching at up to (ξ − ξ_off)/Δt at the interactive margin. The rows act from one ramp
# (δ_i − δ_s) farther out, where (2ξ − ξ_off)/Δt is allowed: a feature arriving faster than that
# has the rest of its deceleration asked in one step (activation jumps). ξ_off = 1e-4 makes it
# recede at 0.02/s at e_s.
fov:                       # eq. 23: keep the tracked features (target, landmark) in the image
  enabled: false
  safety_px: 8.0           # δ_s
  interactive_px: 30.0     # δ_i (> δ_s)
  xi: 0.004                # 0.8/s: fov's landmark enters at 0.64/s; with 0.003 (0.6/s) the row's
                           # first step asked q̈ of 108 rad/s² and a foot turned 70 mrad (9 mm slip)
  xi_off: 1.0e-4
  hard: true               # slacks held at 0, released for a tick only if the QP is infeasible
  slack_weight: 1.0e+4     # eq. 15: w of the slacks when released (or always, if hard: false);
                           # above every task (CoM 1000); 1e5+ made DAQP slow (conditioning)
  use_Le_dot: true
occlusion:                 # eq. 24: keep the wall's sampled edge out of the image
  enabled: false
  safety_px: 8.0           # δ_s, δ_i: outside the image's edges (as fov's, inside them)
  interactive_px: 30.0
  xi: 0.003                # 0.6/s: the wall's points enter slower (gaze_occlusion slips 0.5 mm)
  xi_off: 1.0e-4
  hard: true               # as fov's
  slack_weight: 1.0e+4
  use_Le_dot: true

landmark:                  # a second tracked feature (a static sphere), detected in the image,
  enabled: false           # not servoed: only the field-of-view constraint keeps it in view
  position_m: [1.2, -0.25, 0.7]  # world [m]
  radius_m: 0.04           # [m]
  color: cyan              # not a colour of the hand marker's dots (they can be in view)

wall:                      # the occluder: a box in PyBullet, rendered in the camera image
  enabled: false
  center_m: [-0.3, 0.47, 1.0]       # world [m]
  half_extents_m: [0.65, 0.02, 1.0]  # [m]
  edge_start_m: [0.35, 0.45, 0.6]  # its edge closest to the robot (known a priori, as in the paper)
  edge_end_m: [0.35, 0.45, 1.8]
  edge_points: 5           # N sampled point features (the paper); more close the gaps between them
