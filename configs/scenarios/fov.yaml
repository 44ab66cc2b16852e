# fov (paper Sec. III, eq. 23): the gaze follows a fast (1 s) but continuous target motion far to
# the left, while a second tracked feature (a cyan landmark on the right, detected in the image,
# not servoed) must stay in the image. Without the constraint the gaze pushes the landmark out;
# with it, the landmark stays in and the gaze stops short of centring the target.
scenario: fov
duration_s: 8.0
camera:
  enabled: true
target:
  enabled: true
  moves:
    - {t_s: 1.0, position_m: [1.14, 0.60, 0.88], duration_s: 1.0}
    - {t_s: 5.0, position_m: [1.14, -0.03, 0.88], duration_s: 1.0}
landmark:
  enabled: true
gaze:
  enabled: true
fov:
  enabled: true
