"""kspace: vision-only motion planning and control for robot manipulators.

Plan collision-free paths directly in image space over roadmaps of recorded
image states, and follow them with model-free adaptive visual servoing: no
robot model and no joint encoders at run time.

    import kspace
    arm = kspace.sim.Panda()
    ds = kspace.collect(arm, arm, start=arm.true_joints(), ranges=arm.sweep_ranges(),
                        res=[150, 15, 3], n_frames=600)
    rm = kspace.Roadmap.build(ds, "image")
    plan = rm.plan(0, rm.n_nodes - 1, kspace.Scene.empty())
    result = kspace.run(plan, arm, arm)

A robot is any object with ``limits()``, ``send(qdot)`` and ``stop()`` (and
optionally ``advance(dt)``); a camera is any callable returning an
``(n_keypoints, 2)`` array of pixels, NaN where a keypoint was not seen
(``docs/python.md``).
"""

from ._native import (
    Dataset,
    Detector,
    KspaceError,
    Model,
    NoPathError,
    Plan,
    Roadmap,
    RobotError,
    RunResult,
    Scene,
    __version__,
    collect,
    run,
    train,
)
from . import sim

__all__ = [
    "Dataset",
    "Detector",
    "KspaceError",
    "Model",
    "NoPathError",
    "Plan",
    "Roadmap",
    "RobotError",
    "RunResult",
    "Scene",
    "__version__",
    "collect",
    "run",
    "sim",
    "train",
]
