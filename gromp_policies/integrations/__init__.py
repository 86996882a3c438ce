"""Bridges to third-party robot-learning libraries (optional extras).

* :mod:`gromp_policies.integrations.lerobot`: LeRobot datasets and policies
  (``pip install "gromp-gym[lerobot]"``, in an environment of its own).

Importing this package imports none of them.
"""
