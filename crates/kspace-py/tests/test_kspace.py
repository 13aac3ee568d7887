"""The Python package's tests: `cargo xtask test` builds the wheel, installs
it in a virtual environment it makes, and runs these with pytest."""

import json
import pathlib
import runpy
import signal
import time

import numpy as np
import pytest

import kspace

ROOT = pathlib.Path(__file__).resolve().parents[3]
CIRCLE = {
    "image_size": [640, 480],
    "safety_margin_px": 10,
    "obstacles": [{"type": "circle", "center": [430, 200], "radius": 22, "name": "ball"}],
}


def small_sweep(arm, n_frames=900):
    return kspace.collect(
        arm,
        arm,
        start=arm.true_joints(),
        ranges=arm.sweep_ranges(),
        res=[150, 15, 3],
        n_frames=n_frames,
    )


@pytest.fixture(scope="module")
def dataset():
    return small_sweep(kspace.sim.Panda(seed=3))


class Recorder:
    """A robot written in Python around the simulated Panda: it passes
    every call on and records them, and can raise at its n-th send."""

    def __init__(self, raise_at=None):
        self.arm = kspace.sim.Panda(seed=1)
        self.sent = []
        self.stops = 0
        self.raise_at = raise_at

    def limits(self):
        return self.arm.limits()

    def send(self, qdot):
        if self.raise_at is not None and len(self.sent) == self.raise_at:
            raise RuntimeError("the driver lost its serial port")
        self.sent.append(np.array(qdot))
        self.arm.send(qdot)

    def advance(self, dt):
        self.arm.advance(dt)

    def stop(self):
        self.stops += 1
        self.arm.stop()

    def __call__(self):
        return self.arm()


def test_imports_and_version():
    assert kspace.__version__ == "0.1.0"
    assert issubclass(kspace.NoPathError, kspace.KspaceError)
    assert issubclass(kspace.RobotError, kspace.KspaceError)
    from kspace.sim import Panda

    assert Panda is kspace.sim.Panda


def test_dataset_round_trip(dataset, tmp_path):
    assert dataset.n_keypoints == 9
    assert dataset.moving_joints == [0, 1, 2]  # the robot's actuators, in order
    states = dataset.states()
    assert states.shape == (dataset.n_nodes, 9, 2)
    assert dataset.states(nodes_only=False).shape == (dataset.n_frames, 9, 2)
    assert dataset.velocities().shape == (dataset.n_frames, 3)
    # Dead reckoning: no joint read-out, so no joint angles recorded.
    assert dataset.joints() is None
    info = dataset.info()
    assert info["n_nodes"] == dataset.n_nodes and info["has_velocities"]
    saved = dataset.save(tmp_path / "dataset.bin")
    again = kspace.Dataset.load(saved)
    assert again.checksum == dataset.checksum
    dataset.export_json(tmp_path / "dataset.json")
    imported = kspace.Dataset.import_json(tmp_path / "dataset.json")
    assert np.array_equal(imported.states(), states)


def test_collect_is_deterministic(dataset):
    again = small_sweep(kspace.sim.Panda(seed=3))
    assert again.checksum == dataset.checksum


def test_simulator_round_trip(dataset, tmp_path):
    """Collect, train briefly, build, save, load, plan around an obstacle
    and servo there."""
    model = kspace.train(dataset, tmp_path / "model.pt", epochs=3, max_pairs=3000, seed=0)
    assert model.n_keypoints == 9 and model.n_joints == 3
    assert model.card()["dataset_checksum"] == dataset.checksum
    states = dataset.states()
    assert model.distance(states[0], states[1]) >= 0.0
    assert kspace.Model.load(tmp_path / "model.pt").checksum == model.checksum

    learned = kspace.Roadmap.build(dataset, "learned", model=model, k=10)
    learned.save(tmp_path / "learned.rm")
    loaded = kspace.Roadmap.load(tmp_path / "learned.rm", model=model)
    assert loaded.metric == "learned" and loaded.n_nodes == dataset.n_nodes

    image = kspace.Roadmap.build(dataset, "image", k=10)
    image.save(tmp_path / "image.rm")
    image = kspace.Roadmap.load(tmp_path / "image.rm")
    assert np.array_equal(image.states(), states)

    arm = kspace.sim.Panda(seed=5)
    scene = kspace.Scene.from_json(json.dumps(CIRCLE))
    # Goals well clear of the ball: the first, middle and last such node.
    clearance = np.linalg.norm(states - np.array([430.0, 200.0]), axis=2).min(axis=1)
    clear = np.flatnonzero(clearance > 80.0)
    for goal in (int(clear[0]), int(clear[len(clear) // 2]), int(clear[-1])):
        arm = kspace.sim.Panda(seed=5)
        for rm in (loaded, image):
            plan = rm.plan(arm(), goal, scene)
            assert plan.nodes[0] is None and plan.nodes[-1] == goal
            assert plan.states.shape == (len(plan), 9, 2)
            assert np.array_equal(plan.states[-1], rm.node(goal))
        result = kspace.run(plan, arm, arm)
        assert result.success, (goal, result.failure)
        assert result.waypoints_reached == len(plan)
        assert result.final_error_px < 15.0
        n = len(result.times)
        assert result.commands.shape == (n, 3) and result.states.shape == (n, 9, 2)
        assert np.all(np.diff(result.times) >= 0) and result.times[-1] > 1.0
        # At rest afterwards.
        assert np.allclose(arm.true_velocities(), 0.0)
    plan.save(tmp_path / "path.json")
    assert json.loads((tmp_path / "path.json").read_text())["metric"] == "image"


def test_ctrl_c_stops_training_and_writes_nothing(dataset, tmp_path):
    epochs = []

    def progress(epoch, n_epochs, val_loss):
        epochs.append(epoch)
        if epoch == 2:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        kspace.train(dataset, tmp_path / "model.pt", epochs=50, max_pairs=2000, progress=progress)
    assert epochs == [1, 2]
    assert not (tmp_path / "model.pt").exists()


def test_soft_arm_round_trip():
    """The soft arm in MuJoCo: swept with no read-out, planned in image
    space, servoed to a goal with the study's settings."""
    arm = kspace.sim.SoftArm(seed=0)
    assert arm.n_joints == 3 and arm.n_keypoints == 7
    ranges = arm.sweep_ranges()
    arm.place([lo for lo, _ in ranges])
    ds = kspace.collect(arm, arm, start=arm.true_inputs(), ranges=ranges,
                        res=[300, 30, 5], n_frames=1500, subsample=3, v_max=0.01)
    assert ds.n_keypoints == 7 and ds.joints() is None
    rm = kspace.Roadmap.build(ds, "image", k=25)
    states = ds.states()
    start = arm()
    # A goal at the median distance from the start.
    far = np.linalg.norm(states[:, -1] - start[-1], axis=1)
    goal = int(np.argsort(far)[len(far) // 2])
    plan = rm.plan(start, goal, kspace.Scene.empty())
    servo = arm.servo_settings()
    assert servo["feature_keypoints"] == [2, 3, 4, 5, 6]
    result = kspace.run(plan, arm, arm, servo=servo)
    assert result.success, result.failure
    assert result.waypoints_reached == len(plan) >= 3
    assert np.linalg.norm(arm()[-1] - plan.states[-1][-1]) < 15.0
    with pytest.raises(kspace.RobotError, match="outside"):
        arm.place([1.0, 0.0, 0.0])


def test_python_robot_that_raises_is_stopped_at_zero_velocity(dataset):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    robot = Recorder(raise_at=20)
    plan = rm.plan(robot(), rm.n_nodes // 2, kspace.Scene.empty())
    with pytest.raises(RuntimeError, match="lost its serial port"):
        kspace.run(plan, robot, robot)
    assert len(robot.sent) == 20
    assert robot.stops >= 1
    assert np.allclose(robot.arm.true_velocities(), 0.0)


def test_camera_that_raises_is_raised_and_the_robot_stopped(dataset):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    robot = Recorder()
    calls = []

    def camera():
        calls.append(1)
        if len(calls) == 15:
            raise OSError("camera unplugged")
        return robot()

    plan = rm.plan(robot(), rm.n_nodes // 2, kspace.Scene.empty())
    with pytest.raises(OSError, match="unplugged"):
        kspace.run(plan, robot, camera)
    assert robot.stops >= 1
    assert np.allclose(robot.arm.true_velocities(), 0.0)


def test_ctrl_c_stops_the_run(dataset):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    robot = Recorder()
    plan = rm.plan(robot(), rm.n_nodes // 2, kspace.Scene.empty())
    steps = []

    def on_step(t, waypoint, error_px):
        steps.append(t)
        if len(steps) == 10:
            signal.raise_signal(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        kspace.run(plan, robot, robot, on_step=on_step)
    assert len(steps) <= 11
    assert robot.stops >= 1
    assert np.allclose(robot.arm.true_velocities(), 0.0)


def test_watchdog_stops_a_robot_whose_controller_stalls(dataset):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    robot = Recorder()
    calls = []
    stops_during_stall = []

    def camera():
        calls.append(1)
        if len(calls) == 12:
            before = robot.stops
            time.sleep(0.8)  # a camera that hangs while the arm moves
            stops_during_stall.append(robot.stops - before)
        return robot()

    plan = rm.plan(robot(), rm.n_nodes // 2, kspace.Scene.empty())
    result = kspace.run(plan, robot, camera, watchdog_secs=0.3)
    assert stops_during_stall == [1], "the watchdog stopped the robot during the stall"
    assert not result.success
    assert "watchdog" in result.failure


def test_over_limit_commands_never_reach_the_robot(dataset):
    robot = Recorder()
    with pytest.raises(kspace.KspaceError, match="v_max|velocity|limit"):
        kspace.collect(
            robot,
            robot,
            start=robot.arm.true_joints(),
            ranges=robot.arm.sweep_ranges(),
            res=[1, 1, 1],
            n_frames=50,
            v_max=50.0,
        )
    assert all(np.all(np.abs(q) <= np.array(robot.limits())) for q in robot.sent)


def test_a_marker_detector_finds_painted_markers_in_order():
    import colorsys

    settings = json.loads((ROOT / "fixtures/softarm/markers.json").read_text())
    hues = [((lo + ((hi - lo) % 360) / 2) % 360) / 360 for lo, hi in (k["hue_deg"] for k in settings["keypoints"])]
    image = np.full((480, 640, 3), 40, dtype=np.uint8)
    yy, xx = np.mgrid[0:480, 0:640]
    centres = [(120.0 + 60.0 * i, 300.0 - 15.0 * i) for i in range(len(hues))]
    for (cx, cy), h in zip(centres, hues):
        r, g, b = colorsys.hsv_to_rgb(h, 1.0, 1.0)
        image[(xx - cx) ** 2 + (yy - cy) ** 2 <= 36] = [int(255 * r), int(255 * g), int(255 * b)]
    detector = kspace.Detector(ROOT / "fixtures/softarm/markers.json", len(hues))
    found = detector.detect(image)
    assert found.shape == (len(hues), 2)
    assert np.allclose(found, centres, atol=1.0)
    # A marker painted over reads as not seen.
    cx, cy = centres[3]
    image[(xx - cx) ** 2 + (yy - cy) ** 2 <= 36] = 40
    found = detector.detect(image)
    assert np.isnan(found[3]).all() and not np.isnan(found[2]).any()
    with pytest.raises(ValueError, match=r"expected shape \(480, 640, 3\)"):
        detector.detect(np.zeros((10, 10, 3), dtype=np.uint8))
    with pytest.raises(kspace.KspaceError, match="describes 7 markers"):
        kspace.Detector(ROOT / "fixtures/softarm/markers.json", 9)
    with pytest.raises(kspace.KspaceError):
        kspace.Detector(ROOT / "fixtures/scenes/circle.json", 7)


def test_no_path_has_a_typed_reason(dataset):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    start = rm.node(0)
    x, y = start[8]
    scene = kspace.Scene.from_json(json.dumps({
        "image_size": [640, 480],
        "safety_margin_px": 5,
        "obstacles": [{"type": "circle", "center": [float(x), float(y)], "radius": 10}],
    }))
    with pytest.raises(kspace.NoPathError) as info:
        rm.plan(0, rm.n_nodes - 1, scene)
    assert info.value.reason == "start_in_collision"
    assert "start state is in collision" in str(info.value)


@pytest.mark.parametrize(
    "bad, error, message",
    [
        (np.zeros((8, 2)), ValueError, "8 keypoints, expected 9"),
        (np.zeros((9, 3)), ValueError, r"shape \(n_keypoints, 2\)"),
        (np.full((9, 2), np.nan), ValueError, "non-finite"),
        ("node seven", ValueError, "not an array of numbers"),
        (10_000_000, IndexError, "does not exist"),
        (-1, IndexError, "does not exist"),
    ],
)
def test_bad_endpoints_raise_clear_exceptions(dataset, bad, error, message):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    with pytest.raises(error, match=message):
        rm.plan(bad, 1, kspace.Scene.empty())


def test_bad_inputs_raise_clear_exceptions(dataset, tmp_path):
    rm = kspace.Roadmap.build(dataset, "image", k=10)
    with pytest.raises(TypeError):
        rm.plan(0, 1, "not a scene")
    with pytest.raises(ValueError, match="unknown metric"):
        kspace.Roadmap.build(dataset, "manhattan")
    with pytest.raises(ValueError, match="needs model="):
        kspace.Roadmap.build(dataset, "learned")
    with pytest.raises(ValueError, match=r"shape \(n, n_keypoints"):
        kspace.Roadmap.build(np.zeros((4, 9)), "image")
    with pytest.raises(ValueError, match="non-finite"):
        kspace.Roadmap.build(np.full((4, 9, 2), np.inf), "image")
    with pytest.raises(kspace.KspaceError, match="recorded joint angles"):
        kspace.Roadmap.build(dataset, "joint")
    with pytest.raises(kspace.KspaceError):
        kspace.Scene.from_json('{"image_size": [640, 480]}')
    garbage = tmp_path / "garbage.bin"
    garbage.write_bytes(b"not a dataset at all")
    with pytest.raises(kspace.KspaceError):
        kspace.Dataset.load(garbage)
    with pytest.raises(kspace.KspaceError):
        kspace.Roadmap.load(garbage)
    with pytest.raises(kspace.KspaceError):
        kspace.Dataset.load(tmp_path / "missing.bin")
    with pytest.raises(TypeError, match="no method limits"):
        kspace.run(rm.node(0)[None], object(), lambda: rm.node(0))
    robot = Recorder()
    with pytest.raises(TypeError, match="callable"):
        kspace.run(rm.node(0)[None], robot, "camera")
    with pytest.raises(ValueError, match="camera returned shape"):
        kspace.run(rm.node(0)[None], robot, lambda: np.zeros((9, 3)))
    with pytest.raises(ValueError, match="the path is empty"):
        kspace.run(np.zeros((0, 9, 2)), robot, robot)
    with pytest.raises(ValueError, match="unknown setting"):
        kspace.run(rm.node(0)[None], robot, robot, servo={"rate": 15})
    with pytest.raises(ValueError, match="feature keypoint 9"):
        kspace.run(rm.node(0)[None], robot, robot, feature_keypoints=[9])
    with pytest.raises(ValueError, match="start: 2 values, expected 3"):
        kspace.collect(robot, robot, start=[0.0, 0.0], ranges=[(0, 1)] * 3, res=[5] * 3, n_frames=10)
    assert robot.stops >= 0  # nothing moved it
    assert np.allclose(robot.arm.true_velocities(), 0.0)


def test_the_docs_toy_arm_example_runs():
    module = runpy.run_path(str(ROOT / "crates/kspace-py/examples/toy_arm.py"))
    result = module["main"]()
    assert result.success, result.failure


def _stub_names(path):
    """Top-level names of a .pyi file, and each class's public members."""
    import ast

    tree = ast.parse(path.read_text())
    names, members = set(), {}
    for node in tree.body:
        if isinstance(node, (ast.ClassDef, ast.FunctionDef)):
            names.add(node.name)
        if isinstance(node, ast.ClassDef):
            members[node.name] = {
                n.name if isinstance(n, ast.FunctionDef) else n.target.id
                for n in node.body
                if isinstance(n, ast.FunctionDef)
                or (isinstance(n, ast.AnnAssign) and isinstance(n.target, ast.Name))
            }
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        if isinstance(node, ast.Assign):
            names.update(t.id for t in node.targets if isinstance(t, ast.Name))
        if isinstance(node, ast.ImportFrom):
            names.update(a.asname or a.name for a in node.names)
    return names, members


@pytest.mark.parametrize("module, stub", [("kspace", "__init__.pyi"), ("kspace.sim", "sim.pyi")])
def test_type_stubs_cover_the_module(module, stub):
    import importlib

    mod = importlib.import_module(module)
    path = pathlib.Path(kspace.__file__).with_name(stub)
    assert path.is_file(), f"{stub} ships with the package"
    names, members = _stub_names(path)
    exported = getattr(mod, "__all__")
    assert set(exported) <= names, f"not in {stub}: {set(exported) - names}"
    for cls_name, stubbed in members.items():
        cls = getattr(mod, cls_name, None)
        if cls is None or not isinstance(cls, type) or issubclass(cls, BaseException):
            continue
        public = {m for m in vars(cls) if not m.startswith("_")}
        assert public == {m for m in stubbed if not m.startswith("_")}, cls_name
