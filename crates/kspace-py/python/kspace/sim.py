"""Simulated arms and cameras, for users without hardware.

``Panda`` is the simulated Franka Panda (joints 2, 4 and 6 commanded) with
a simulated RealSense-like camera: it speaks the robot protocol and is its
own camera, so ``kspace.run(plan, arm, arm)`` drives it. Its ``true_*``
methods are ground truth, for benchmarks and scoring only.

``SoftArm`` is the soft continuum arm in MuJoCo (three tendon-driven
sections, inputs in metres, no joint read-out), seen through its markers;
``docs/softarm.md``.
"""

from ._native import Panda, SoftArm

__all__ = ["Panda", "SoftArm"]
