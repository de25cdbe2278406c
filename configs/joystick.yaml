# Gamepad mapping of `formation joystick` (raw SDL2 joystick axes, as pygame reports them).
#
# Default: Xbox 360/One and PS4/PS5 pads on Linux (xpad, hid-sony/hid-playstation drivers), whose
# axes are 0 left-x, 1 left-y, 2 left trigger, 3 right-x, 4 right-y, 5 right trigger:
#   left stick  = x forward/back and y right/left (horizontal velocity)
#   right stick = z up/down (vertical velocity) and r yaw
# SDL reports stick up as negative, so the two vertical axes are inverted.
# On Windows and macOS (XInput/GameController layout) the right stick is usually axes 2 (x) and
# 3 (y): use `z: {axis: 3, invert: true}` and `r: {axis: 2}` there. Run
# `formation joystick --show-axes` to see which axis moves.
#
# Keys: deadband (fraction of full stick, removed and the rest rescaled), deadman_button (button
# index that must be held for the sticks to count; null = no deadman; e.g. 4 = LB / L1 on Linux),
# axes.<x|y|z|r>: {axis: INDEX, invert: BOOL, deadband: FRACTION (overrides the global one)}.
deadband: 0.08
deadman_button: null
axes:
  x: {axis: 1, invert: true}
  y: {axis: 0, invert: false}
  z: {axis: 4, invert: true}
  r: {axis: 3, invert: false}
