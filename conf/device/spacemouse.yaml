# A 3Dconnexion SpaceMouse (pip install 'peg-torchrl[teleop]'; needs libhidapi-hidraw0
# and read access to its /dev/hidraw* node). Button 0 starts / saves, button 1 discards.
defaults:
  - /_schemas/device/spacemouse@_here_

axis_signs: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
