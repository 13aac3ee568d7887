"""Type stubs of the kspace package (the extension module kspace._native)."""

from os import PathLike
from typing import Any, Callable, Optional, Protocol, Sequence, Union

import numpy as np
import numpy.typing as npt

from . import sim as sim

__version__: str

_Path = Union[str, PathLike[str]]
_State = npt.ArrayLike  # (n_keypoints, 2) pixels
_Array = npt.NDArray[np.float64]

class Robot(Protocol):
    """What kspace.run and kspace.collect drive."""

    def limits(self) -> Sequence[float]:
        """The largest |velocity| of each actuator."""
    def send(self, qdot: _Array) -> None:
        """Sets the velocity target the robot's loop tracks from now on."""
    def stop(self) -> None:
        """Brings the arm to rest and returns once it is there."""
    # Optional: def advance(self, dt: float) -> None (a simulator steps;
    # without it the caller waits dt of wall time).

Camera = Callable[[], Optional[npt.ArrayLike]]
"""Returns the keypoints seen now, (n_keypoints, 2) pixels, NaN rows for
keypoints not seen, or None when nothing was seen."""

class KspaceError(Exception):
    """An error from kspace: its message is the Rust library's."""

class NoPathError(KspaceError):
    """The planner proved there is no collision-free path."""

    reason: str
    """"start_in_collision", "goal_in_collision", "disconnected" or "blocked"."""
    edges_checked: int
    edges_invalidated: int

class RobotError(KspaceError):
    """The robot or camera failed, or broke the protocol; the robot was stopped."""

class Dataset:
    """A recorded dataset: image states, commanded velocities, roadmap nodes."""

    @staticmethod
    def load(path: _Path) -> Dataset: ...
    @staticmethod
    def import_json(path: _Path) -> Dataset: ...
    def save(self, path: _Path) -> str: ...
    def export_json(self, path: _Path) -> None: ...
    @property
    def n_frames(self) -> int: ...
    @property
    def n_nodes(self) -> int: ...
    @property
    def n_keypoints(self) -> int: ...
    @property
    def moving_joints(self) -> list[int]: ...
    @property
    def checksum(self) -> str: ...
    def info(self) -> dict[str, Any]: ...
    def states(self, nodes_only: bool = True) -> _Array:
        """(n, n_keypoints, 2) pixels."""
    def velocities(self) -> Optional[_Array]:
        """(n_frames, n_joints) commanded velocities, or None."""
    def joints(self) -> Optional[_Array]:
        """(n_frames, n_joints) ground-truth joint angles (benchmarks), or None."""
    def __len__(self) -> int: ...

class Detector:
    """Keypoints from an RGB picture: marker settings (.json) or a TorchScript model (.pt)."""

    def __init__(
        self,
        path: _Path,
        n_keypoints: int,
        *,
        image_size: tuple[int, int] = (640, 480),
        min_confidence: float = 0.25,
    ) -> None: ...
    @property
    def n_keypoints(self) -> int: ...
    def detect(self, image: npt.NDArray[np.uint8]) -> _Array:
        """(n_keypoints, 2) pixels, NaN rows for keypoints not found."""

class Model:
    """A trained learned distance (TorchScript) with its model card."""

    @staticmethod
    def load(path: _Path, n_keypoints: Optional[int] = None) -> Model: ...
    @property
    def path(self) -> str: ...
    @property
    def n_keypoints(self) -> int: ...
    @property
    def n_joints(self) -> int: ...
    @property
    def checksum(self) -> str: ...
    def distance(self, a: _State, b: _State) -> float: ...
    def card(self) -> dict[str, Any]: ...

class Scene:
    """Obstacles in the camera's image, grown by a safety margin."""

    @staticmethod
    def from_json(text: str) -> Scene: ...
    @staticmethod
    def load(path: _Path) -> Scene: ...
    @staticmethod
    def empty(image_size: tuple[int, int] = (640, 480)) -> Scene: ...
    def to_json(self) -> str: ...
    @property
    def n_obstacles(self) -> int: ...
    @property
    def safety_margin_px(self) -> float: ...

class Plan:
    """A planned path and what finding it cost."""

    nodes: list[Optional[int]]
    cost: float
    edges_checked: int
    edges_invalidated: int
    searches: int
    planning_secs: float
    metric: str
    @property
    def states(self) -> _Array:
        """(n_waypoints, n_keypoints, 2) pixels."""
    def save(self, path: _Path) -> None: ...
    def __len__(self) -> int: ...

class Roadmap:
    """A roadmap over image states and the metric it was built with."""

    @staticmethod
    def build(
        nodes: Union[Dataset, npt.ArrayLike],
        metric: str = "image",
        *,
        model: Optional[Model] = None,
        k: int = 25,
    ) -> Roadmap: ...
    @staticmethod
    def load(path: _Path, model: Union[Model, _Path, None] = None) -> Roadmap: ...
    def save(self, path: _Path) -> None: ...
    @property
    def n_nodes(self) -> int: ...
    @property
    def n_keypoints(self) -> int: ...
    @property
    def metric(self) -> str: ...
    def node(self, idx: int) -> _Array: ...
    def states(self) -> _Array: ...
    def stats(self) -> dict[str, Any]: ...
    def plan(
        self,
        start: Union[int, _State],
        goal: Union[int, _State],
        scene: Scene,
        *,
        check: str = "swept",
        body_radii_px: Optional[Sequence[float]] = None,
    ) -> Plan: ...

class RunResult:
    """How a run ended, and every control step."""

    success: bool
    failure: Optional[str]
    failure_kind: Optional[str]
    waypoints_reached: int
    waypoints: int
    final_error_px: float
    held_frames: int
    @property
    def times(self) -> _Array: ...
    @property
    def errors_px(self) -> _Array: ...
    @property
    def commands(self) -> _Array: ...
    @property
    def states(self) -> _Array: ...
    @property
    def waypoint_of_step(self) -> list[Optional[int]]: ...
    def __bool__(self) -> bool: ...

def train(
    dataset: Dataset,
    out: _Path,
    *,
    epochs: int = 60,
    batch_size: int = 256,
    learning_rate: float = 1e-3,
    patience: int = 15,
    seed: int = 0,
    max_pairs: int = 0,
    chains_per_frame: int = 3,
    progress: Optional[Callable[[int, int, float], None]] = None,
) -> Model: ...
def collect(
    robot: Robot,
    camera: Camera,
    *,
    start: npt.ArrayLike,
    ranges: Sequence[tuple[float, float]],
    res: Sequence[int],
    n_frames: int,
    frame_hz: float = 15.0,
    v_max: float = 1.0,
    subsample: int = 5,
    border_px: float = 10.0,
    image_size: tuple[int, int] = (640, 480),
    description: str = "a robot written in Python",
    watchdog_secs: Optional[float] = 1.0,
    progress: Optional[Callable[[int, int], None]] = None,
) -> Dataset: ...
def run(
    path: Union[Plan, npt.ArrayLike],
    robot: Robot,
    camera: Camera,
    *,
    feature_keypoints: Optional[Sequence[int]] = None,
    servo: Optional[dict[str, Any]] = None,
    watchdog_secs: Optional[float] = 1.0,
    image_size: tuple[int, int] = (640, 480),
    on_step: Optional[Callable[[float, Optional[int], float], None]] = None,
) -> RunResult: ...
