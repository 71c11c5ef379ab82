"""The studies: the techniques compared (``baselines``, ``learned``), one episode run and logged
(``episodes``), the comparison over many worlds (``evaluation``) with its statistics, and the tables,
figures and movies made from it (``report``, ``viz``, ``animation``).

Built on ``sim``, the policies and the policy files of ``training``; nothing in ``sim`` or
``training`` imports from here.
"""
