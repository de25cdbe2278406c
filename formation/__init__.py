"""The app layer: the ``formation`` command and what sits on top of everything else.

``cli`` (the subcommands), ``check_cmd`` (``formation check``), ``simulate`` (in-process closed loop),
``demo`` (simulator + ground station + report), ``report``, ``metrics``, ``bench`` / ``bench_faults``,
``joystick*`` (the joystick tool), ``keygen``, ``progress``.

May import every package of ours; nothing of ours imports it.
"""
