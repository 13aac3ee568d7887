"""Your own arm and camera from Python: the toy arm of
crates/kspace-ui/examples/your_robot.rs, rewritten as a Python class.

Three joints whose nine keypoints move linearly with the joint angles, seen
exactly. A real arm's class looks the same: send() streams the target to
its driver (serial, ROS, a vendor SDK), advance() is left out (the caller
then waits the control period in real time), stop() brings it to rest.

    python crates/kspace-py/examples/toy_arm.py
"""

import itertools

import numpy as np

import kspace


def keypoints(q):
    """Keypoint k at joint angles q: a fixed chain moved by a fixed image
    Jacobian (pixels per radian), nothing like a real arm's, which the
    servo estimates online anyway."""
    k = np.arange(9.0)
    s = k / 8.0
    x = 200.0 + 30.0 * k + 120.0 * s * q[0] + 60.0 * s * s * q[1]
    y = 330.0 - 10.0 * k - 90.0 * s * q[1] + 50.0 * s * q[2]
    return np.stack([x, y], axis=1)


class ToyArm:
    """The robot protocol: limits(), send(qdot), stop(), and here advance(dt)
    because the toy keeps its own clock."""

    def __init__(self):
        self.q = np.zeros(3)
        self.qdot = np.zeros(3)
        self.sent = []

    def limits(self):
        return [1.0, 1.0, 1.0]  # largest |velocity| of each joint, rad/s

    def send(self, qdot):
        self.qdot = np.asarray(qdot, dtype=float)
        self.sent.append(self.qdot.copy())

    def advance(self, dt):
        self.q = self.q + self.qdot * dt

    def stop(self):
        self.qdot = np.zeros(3)


def main():
    arm = ToyArm()

    def camera():
        return keypoints(arm.q)  # (9, 2) pixels; NaN rows for unseen keypoints

    # The toy's roadmap: image states on a grid of joint angles, as a sweep
    # would record them (kspace.collect records them from the arm itself).
    grid = [-0.6, -0.3, 0.0, 0.3, 0.6]
    nodes = np.array([keypoints(q) for q in itertools.product(grid, grid, grid)])
    roadmap = kspace.Roadmap.build(nodes, "image", k=10)

    # A round obstacle between the start and the goal, in pixels.
    scene = kspace.Scene.from_json(
        '{"image_size": [640, 480], "safety_margin_px": 5,'
        ' "obstacles": [{"type": "circle", "center": [420, 180], "radius": 12}]}'
    )
    plan = roadmap.plan(camera(), 124, scene)
    print(f"planned {len(plan)} waypoints in {plan.planning_secs * 1e3:.2f} ms"
          f" ({plan.edges_checked} edges checked)")

    result = kspace.run(plan, arm, camera)
    print(result)
    return result


if __name__ == "__main__":
    raise SystemExit(0 if main().success else 1)
