"""What a Python plan() call costs beyond the Rust query it runs.

    python crates/kspace-py/benches/plan_overhead.py   (with the release wheel installed)

Builds an image roadmap of about 3,000 nodes from a sweep of the simulated
Panda (and a learned one, trained briefly), then times `Roadmap.plan` from
Python around the circle scene between seeded random node pairs. Each
call's `planning_secs` is the Rust query alone (timed inside the call,
around `Roadmap::query`); the overhead is the rest of the call: argument
conversion, the edge checker's set-up (which the CLI's plan does too) and
the result's arrays. Prints the median and 95th percentile of both.
"""

import pathlib
import random
import statistics
import tempfile
import time

import kspace

ROOT = pathlib.Path(__file__).resolve().parents[3]


def measure(rm, scene, pairs):
    wall, inner = [], []
    for start, goal in pairs:
        t = time.perf_counter()
        try:
            plan = rm.plan(start, goal, scene)
        except kspace.NoPathError:
            continue
        wall.append(time.perf_counter() - t)
        inner.append(plan.planning_secs)
    over = sorted(w - i for w, i in zip(wall, inner))
    inner = sorted(inner)
    q = lambda xs, p: xs[min(len(xs) - 1, int(p * len(xs)))] * 1e3
    print(
        f"{rm.metric:8s} {rm.n_nodes} nodes, {len(over)} queries: "
        f"Rust query median {q(inner, 0.5):.3f} ms (p95 {q(inner, 0.95):.3f}); "
        f"Python overhead median {q(over, 0.5):.3f} ms (p95 {q(over, 0.95):.3f}, mean {statistics.mean(over) * 1e3:.3f})"
    )


def main():
    arm = kspace.sim.Panda(seed=1)
    ds = kspace.collect(arm, arm, start=arm.true_joints(), ranges=arm.sweep_ranges(),
                        res=[1500, 150, 15], n_frames=15000, subsample=5)
    scene = kspace.Scene.load(ROOT / "fixtures/scenes/circle.json")
    rng = random.Random(7)
    image = kspace.Roadmap.build(ds, "image", k=25)
    pairs = [(rng.randrange(image.n_nodes), rng.randrange(image.n_nodes)) for _ in range(1000)]
    for _ in range(2):  # the second pass is the one reported
        measure(image, scene, pairs[:100])
    measure(image, scene, pairs)
    with tempfile.TemporaryDirectory() as d:
        model = kspace.train(ds, pathlib.Path(d) / "model.pt", epochs=10, max_pairs=20000)
        learned = kspace.Roadmap.build(ds, "learned", model=model, k=25)
        measure(learned, scene, pairs[:100])
        measure(learned, scene, pairs)


if __name__ == "__main__":
    main()
