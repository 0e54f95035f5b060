# The ideal cell: no latency, lag or sensor error, the nominal parts (the default; every
# figure of the README is measured with it).
defaults:
  - /_schemas/env/robot/model@_here_
