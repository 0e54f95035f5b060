# Keys in MuJoCo's viewer. Defaults (peg_torchrl.collection.devices.DEFAULT_BINDINGS):
#   Left/Right, Down/Up: lateral force x, y   Delete/Insert, End/Home: roll, pitch torque
#   7: downward force off/on   6: centre      Enter: start / save   8: discard   9: quit
# Rebind with e.g. device.bindings.discard=F12 device.bindings.quit=null
defaults:
  - /_schemas/device/keyboard@_here_

step: 0.5            # fraction of full scale per key press (auto-repeat while held)
return_time_s: 0.3   # s; released keys fall back to 0 (null: they stay)
