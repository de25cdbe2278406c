# The gamepad of `formation joystick`: which raw SDL2 joystick axis (as pygame reports them) is each
# physical stick direction. What each stick does is not here: that is QGroundControl's stick mode,
# `formation joystick --stick-mode 1|2|3|4` (default 2: left stick climb + yaw, right stick
# forward/back + right/left; README "Watching with QGroundControl, and its joystick" has the table).
#
# Default: Xbox 360/One and PS4/PS5 pads on Linux (xpad, hid-sony/hid-playstation drivers), whose
# axes are 0 left-x, 1 left-y, 2 left trigger, 3 right-x, 4 right-y, 5 right trigger.
# Each direction must read +1 for stick right and stick up (away from you); SDL reports stick up as
# negative, so the two vertical axes are inverted.
# On Windows and macOS (XInput/GameController layout) the right stick is usually axes 2 (x) and
# 3 (y): use `right_x: {axis: 2}` and `right_y: {axis: 3, invert: true}` there. Run
# `formation joystick --show-axes` to see which axis moves.
#
# Keys: deadband (fraction of full stick, removed and the rest rescaled), deadman_button (button
# index that must be held for the sticks to count; null = no deadman; e.g. 4 = LB / L1 on Linux),
# sticks.<left_x|left_y|right_x|right_y>: {axis: INDEX, invert: BOOL, deadband: FRACTION (overrides
# the global one)}.
deadband: 0.08
deadman_button: null
sticks:
  left_x: {axis: 0, invert: false}
  left_y: {axis: 1, invert: true}
  right_x: {axis: 3, invert: false}
  right_y: {axis: 4, invert: true}
