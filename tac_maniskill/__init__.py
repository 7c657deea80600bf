"""tac-maniskill: ManiSkill3 tasks with procedurally generated objects and object-centric
task-axes controllers (Sharma & Kroemer, ICRA 2021).

``import tac_maniskill`` registers ``TAC-ButtonPress-v1``, ``TAC-BlockTumble-v1`` and
``TAC-DoorOpen-v1`` with ManiSkill and gymnasium. ``tac_maniskill.TACWrapper`` (the
controller-composition wrapper) is imported on first use.
"""

__version__ = "0.1.0"

from tac_maniskill import envs  # noqa: F401,E402  (registers the tasks)


def __getattr__(name):
    # lazy, so that importing the package (and registering the tasks) stays cheap
    if name == "TACWrapper":
        from tac_maniskill.wrapper import TACWrapper

        return TACWrapper
    raise AttributeError(f"module 'tac_maniskill' has no attribute {name!r}")
