"""The simulator: worlds, the laser, the belief map, frontiers and their candidates, planning, the
observation and the environment that steps them (docs/design.md#pipeline).

Lower modules never import higher ones: ``grid -> worlds -> lidar -> mapping -> candidates ->
frontiers -> planning``, then ``observation`` (the 3 x 64 x 64 picture) and, on top, ``env``, which
uses them all with ``metrics`` (reward (6), objective (2)) and ``batching``. Nothing in ``sim``
imports from the rest of jaxplore except ``config`` and ``validation``.
"""
