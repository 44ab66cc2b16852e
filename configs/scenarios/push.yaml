# push: stand, and a push on the torso (default 60 N sideways for 0.2 s at t = 2 s).
scenario: push
push:
  enabled: true
