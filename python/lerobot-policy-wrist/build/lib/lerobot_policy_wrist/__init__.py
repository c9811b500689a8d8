"""LeRobot policy plugin: a policy of type ``wrist`` runs a wrist blob in LeRobot's tools.

Installed next to LeRobot (0.7.1), it is imported by ``register_third_party_plugins()`` in
``lerobot-eval``, ``lerobot-train``, ``lerobot-record`` and the policy server. A policy folder
made by ``wrist export-lerobot BLOB DIR`` then runs with ``lerobot-eval --policy.path=DIR``.
"""

from .configuration_wrist import WristConfig

__all__ = ["WristConfig"]
