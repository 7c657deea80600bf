"""tac-maniskill: ManiSkill3 tasks with procedurally generated objects and object-centric
task-axes controllers (Sharma & Kroemer, ICRA 2021).

``import tac_maniskill`` registers ``TAC-ButtonPress-v1``, ``TAC-BlockTumble-v1`` and
``TAC-DoorOpen-v1`` with ManiSkill and gymnasium.
"""

__version__ = "0.1.0"

from tac_maniskill import envs  # noqa: F401,E402  (registers the tasks)
