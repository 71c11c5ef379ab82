"""The simulator: worlds, the laser, the belief map, frontiers and their candidates, planning, the
observation and the environment that steps them (docs/design.md#pipeline).

Lower modules never import higher ones: ``grid -> worlds -> lidar -> mapping -> frontiers ->
planning -> env -> observation``; ``metrics`` (reward (6), objective (2)) and ``batching`` sit beside
them. Nothing in ``sim`` imports from the rest of jaxplore except ``config`` and ``validation``.
"""
