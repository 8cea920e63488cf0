"""Worlds the built-in plugins share: file formats of scenes that are not part of the kernel.

`layout`: the office floor layout format, read by the `sapien-indoor` sensor (the scene it draws),
the waypoint policies (the map the expert plans on) and the `layout` set source (the obstacles).
Nothing in `visreach.core` imports from here.
"""
