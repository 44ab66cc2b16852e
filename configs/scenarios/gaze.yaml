# gaze (paper Fig. 2 style, no wall): IBVS keeps the red target at the image centre while the
# target steps right, up, then left; the whole body may move, balance stays a hard constraint.
scenario: gaze
duration_s: 12.0
camera:
  enabled: true
target:
  enabled: true
  moves:                   # steps (duration 0), 3 s apart; right = −y, up = +z (world)
    - {t_s: 1.0, position_m: [1.14, -0.23, 0.88], duration_s: 0.0}
    - {t_s: 4.0, position_m: [1.14, -0.23, 1.08], duration_s: 0.0}
    - {t_s: 7.0, position_m: [1.14, 0.17, 1.08], duration_s: 0.0}
gaze:
  enabled: true
