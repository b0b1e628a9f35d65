"""``pamarm render``: the hitting motion as a video and as the paper's four stills (``fig:video``).

Rolls out ``θ_man``, a tuning run's ``θ_opt`` or an ILC run's ``θ`` plus its learned feedforward
(``pamarm ilc``) on the hitting trajectory (the run's stored arm and control configuration and its
evaluation noise seed, so the motion is that of the run's ``trace_optimized.npz`` or
``trace_final.npz``), draws the arm's true pose at every control tick with
:class:`~pamarm.robot.render.ArmRenderer` (desired pose as a green ghost, time in the corner)
and writes

* ``FILE.mp4``: real-time speed, ``--fps`` frames per second of simulated time (H.264 through
  imageio-ffmpeg);
* ``FILE.png`` beside it: ``fig:video``'s layout, (a) zero position at ``t_rest``, (b) the start
  position at ``t_start``, (c) the end of the hit at ``t_hit + hit_duration``, (d) back to zero
  at the end of the motion.

``--scene table-tennis`` draws the same in the table-tennis scene (:mod:`pamarm.world.scene`): the
arm holds the racket (the motion is rolled out on the arm with the racket's masses) at the table's
end, and a ball flies beside it in the ball's world (:class:`pamarm.world.world.World`, stepped on
the arm's reported joint state), launched so that it reaches the arm at the hit.

Headless machines: MuJoCo's EGL back end (``MUJOCO_GL=egl``; Mesa provides a software EGL),
falling back to OSMesa (``docs/envs.md``).
"""

from __future__ import annotations

import argparse
import json
import logging
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pamarm.config import from_dict
from pamarm.control.controller import PIDFF
from pamarm.control.params import ControlConfig, HittingConfig, load_control_config
from pamarm.control.rollout import ClosedLoop
from pamarm.control.trace import Status
from pamarm.errors import UsageError, require
from pamarm.experiments.common import POLICY_MOTION, SEED_RANGE, Bounded, add_number, bounded_int
from pamarm.learning.store import RESULT_NAME
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import N_DOF
from pamarm.robot.model import Geom
from pamarm.robot.render import CameraView
from pamarm.robot.sim import SimulatedArm

if TYPE_CHECKING:
    from pamarm.world.config import TableTennisConfig
    from pamarm.world.world import World

log = logging.getLogger(__name__)

PARAMS = ("manual", "optimized", "learned", "policy")
"""θ_man, a tuning run's θ_opt, an ILC run's θ plus its learned feedforward, an rl-eval run's policy."""
TITLES = {
    "manual": "θ_man",
    "optimized": "θ_opt",
    "learned": "θ + learned feedforward (ILC)",
    "policy": "residual policy",
}
DEFAULT_FPS = 50
FPS_RANGE = (1, 100)
"""Video frames per second of simulated time: default and accepted range."""
DEFAULT_SIZE = (640, 480)
"""Frame width and height of ``pamarm render``, pixels."""
VIDEO_BLOCK = 8
"""Video frames are a whole number of these pixels wide and high: imageio-ffmpeg's H.264 writer
(``macro_block_size``) would rescale any other size."""
PHASES = ("zero position", "start position", "hitting motion", "back to zero")
"""The panels of ``fig:video`` (a)-(d)."""
SCENES = ("arm", "table-tennis")
"""What ``--scene`` draws: the arm alone (as the paper measured it), or the table-tennis scene."""


@dataclass(frozen=True)
class Motion:
    """A rollout's true arm state at the control rate, N ticks.

    Attributes:
        t: (N,) time, s (several balls one after another, as ``return-balls --video`` draws them,
            restart it at each ball's launch).
        q: (N, 4) true joint angles, rad (what the pictures show, not the encoder readings).
        q_des: (N, 4) reference angles, rad.
        status, reason: how the rollout ended (:class:`~pamarm.control.trace.Status`).
        ball: (N, 3) the ball's position, m, in the table-tennis scene (None: no ball).
        racket_hits: the ball's racket contacts.
    """

    t: np.ndarray
    q: np.ndarray
    q_des: np.ndarray
    status: Status
    reason: str
    ball: np.ndarray | None = None
    racket_hits: int = 0


@dataclass(frozen=True)
class Setup:
    """What to roll out: configurations, parameters ``theta`` (4, 7), the learned feedforward
    ``feedforward`` (N, 4) of an ILC run (None: none) and the noise seed."""

    arm: ArmConfig
    control: ControlConfig
    theta: np.ndarray
    seed: int
    label: str
    feedforward: np.ndarray | None = None


def _run_config(run: Path) -> dict[str, Any]:
    """The stored configuration of the run in ``run`` (a tuning or an ILC run)."""
    from pamarm.learning.store import TrialStore

    if not run.is_dir():
        raise FileNotFoundError(f"RUN_DIR {run} is not a directory")
    with TrialStore.open(run, read_only=True) as store:
        return store.config


def default_params(run_dir: str | Path | None) -> str:
    """The default ``--params``: policy (rl-eval run), learned (ILC run), optimized (tune run), manual."""
    if run_dir is None:
        return "manual"
    if (Path(run_dir) / POLICY_MOTION).is_file():
        return "policy"
    return "learned" if _run_config(Path(run_dir)).get("command") == "ilc" else "optimized"


def load_setup(run_dir: str | Path | None, params: str = "manual", seed: int | None = None) -> Setup:
    """The run's configurations and ``θ_man``, ``θ_opt`` (a tuning run's ``result.json``) or ``θ`` plus
    the learned feedforward (an ILC run's ``feedforward.npz``); the default configurations and
    ``θ_man`` without a run. ``seed`` None: the run's evaluation seed (0 without a run)."""
    if params not in PARAMS or params == "policy":
        raise ValueError(
            f"params must be one of {PARAMS[:3]} here (policy: render an rl-eval run), got {params!r}"
        )
    if run_dir is None:
        if params != "manual":
            raise ValueError(
                f"--params {params} needs a RUN_DIR of pamarm {'tune' if params == 'optimized' else 'ilc'}"
            )
        control = load_control_config()
        return Setup(
            load_arm_config(), control, control.manual.array(), 0 if seed is None else seed, "manual"
        )
    run = Path(run_dir)
    config = _run_config(run)
    if config.get("command") == "ilc":
        return _ilc_setup(run, config, params, seed)
    if params == "learned":
        raise ValueError(f"--params learned needs a RUN_DIR of pamarm ilc; {run} is a pamarm tune run")
    from pamarm.experiments.tuning import stored_control
    from pamarm.learning.tuning import EVALUATION_STREAM, derived_seed

    control = stored_control(config)
    arm = from_dict(ArmConfig, config["arm"])
    if params == "manual":
        theta = control.manual.array()
    else:
        result = run / RESULT_NAME
        if not result.is_file():
            raise FileNotFoundError(f"{result} is missing: the tuning run has not finished")
        theta = np.array(json.loads(result.read_text())["theta_opt"], dtype=float)
    run_seed = derived_seed(int(config["seed"]), EVALUATION_STREAM) if seed is None else seed
    return Setup(arm, control, theta, run_seed, params)


def _ilc_setup(run: Path, config: dict[str, Any], params: str, seed: int | None) -> Setup:
    """An ILC run's ``θ`` plus its learned feedforward (``learned``), or ``θ_man`` (``manual``)."""
    from pamarm.experiments.ilc import load_feedforward, stored_control
    from pamarm.learning.ilc import ILC_EVALUATION_STREAM, derived_seed

    if params == "optimized":
        raise ValueError(f"--params optimized needs a RUN_DIR of pamarm tune; {run} is a pamarm ilc run")
    control = stored_control(config)
    arm = from_dict(ArmConfig, config["arm"])
    run_seed = derived_seed(int(config["seed"]), ILC_EVALUATION_STREAM) if seed is None else seed
    if params == "manual":
        return Setup(arm, control, control.manual.array(), run_seed, params)
    f, theta = load_feedforward(run)
    return Setup(arm, control, theta, run_seed, params, f)


@dataclass(frozen=True)
class FrameSize(Bounded):
    """An argparse ``type``: pixels in ``[lo, hi]`` that are a multiple of ``multiple``."""

    multiple: int = VIDEO_BLOCK

    @property
    def range_text(self) -> str:
        return f"{super().range_text}, a multiple of {self.multiple}"

    def __call__(self, text: str) -> Any:
        value = super().__call__(text)
        if value % self.multiple:
            raise argparse.ArgumentTypeError(
                f"allowed {self.range_text} (the video's block size), got {text!r}"
            )
        return value


def check_video_out(out: Path, replace: bool) -> None:
    """Refuse ``out`` (the video) and its still ``out.png`` before anything is rendered.

    Creates ``out``'s folder if needed.

    Raises:
        UsageError: ``out`` is not an ``.mp4`` name, its folder cannot be created or written, or
            the video or the still exists and ``replace`` is false.
    """
    if out.suffix != ".mp4":
        raise UsageError(f"--out must name an .mp4 file, got {out}")
    for path in (out, out.with_suffix(".png")):
        if path.is_dir():
            raise UsageError(f"--out {out}: {path} is a folder")
        if path.exists() and not replace:
            raise UsageError(f"--out {out}: {path} exists; give --force to replace it or choose another file")
    folder = next(p for p in (out.parent, *out.parent.parents) if p.exists())
    if not folder.is_dir():
        raise UsageError(f"--out {out}: {folder} is a file, not a folder")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=out.parent):
            pass
    except OSError as err:
        raise UsageError(f"--out {out}: cannot write there: {err.strerror or err}") from None


@dataclass(frozen=True)
class Launch:
    """A ball for the table-tennis scene: the world that flies it, its state (9,) and the time, s,
    at which it leaves that state (until then it waits there)."""

    world: World
    state: np.ndarray
    t: float


BALL_SPEED, BALL_FLIGHT_S = 5.0, 0.3
"""The scene's ball: its speed, m/s, when it meets the racket (about the recorded launch speed,
``../shared/data/ball-trajectories/README.md``) and its flight time, s, before that."""


def aimed_launch(setup: Setup, world: World, motion: Motion) -> Launch:
    """A ball that meets the racket's face, along its normal at :data:`BALL_SPEED`, where ``motion``
    (the rollout without the ball) holds the racket halfway through the hit: the world's flight
    run backwards :data:`BALL_FLIGHT_S` from that meeting (no contacts on the way back)."""
    from pamarm.world.ball import flight

    hitting = setup.control.hitting
    t_meet = hitting.t_hit + hitting.hit_duration / 2
    centre, normal = world.racket(motion.q[frame_at(motion, t_meet)])
    meet = np.zeros(9)
    meet[:3] = centre + (world.config.ball.radius + 0.01) * normal
    meet[3:6] = -BALL_SPEED * normal
    state = np.empty(9)
    flight(meet, world.params, -BALL_FLIGHT_S, state)
    return Launch(world, state, t_meet - BALL_FLIGHT_S)


def hit_motion(
    setup: Setup, end_effector: Sequence[Geom] | None = None, launch: Launch | None = None
) -> Motion:
    """Roll out ``setup.theta`` along the hitting motion, keeping the true joint angles per tick.

    ``end_effector``: the arm's hand (None: ``arm.xml``'s box); ``launch``: a ball flown beside the
    arm, its world stepped on each period's reported joint state once the ball is launched."""
    arm = SimulatedArm(setup.arm, end_effector=end_effector)
    reference = setup.control.hitting.reference(arm.dt)
    loop = ClosedLoop(
        arm,
        PIDFF(setup.theta, arm.dt),
        reference,
        monitor=setup.control.safety.monitor(),
        feedforward=setup.feedforward,
    )
    obs = loop.reset(seed=setup.seed)
    q = np.full((loop.n, N_DOF), np.nan)
    ball = None if launch is None else np.full((loop.n, 3), np.nan)
    if launch is not None:
        launch.world.reset(launch.state, obs.q, obs.dq)
    status, reason, n = Status.OK, "", loop.n
    for k in range(loop.n):
        q[k] = arm.q_true
        if ball is not None:
            ball[k] = launch.world.ball[:3]
        reason = loop.check()
        if reason:
            status, n = Status.ABORTED, k + 1
            break
        _, _, p_des = loop.control()
        obs = loop.apply(p_des)
        if launch is not None:
            if obs.t <= launch.t:
                launch.world.reset(launch.state, obs.q, obs.dq)  # still waiting at the launch
            else:
                launch.world.step(obs.q, obs.dq)
    return Motion(
        t=reference.t[:n].copy(),
        q=q[:n],
        q_des=reference.q[:n].copy(),
        status=status,
        reason=reason,
        ball=None if ball is None else ball[:n],
        racket_hits=0 if launch is None else launch.world.racket_hits,
    )


def policy_motion(run_dir: str | Path | None) -> tuple[Setup, Motion]:
    """The motion an ``rl-eval`` run stored (``POLICY_MOTION``) and a setup naming it (default control)."""
    path = Path(run_dir or ".") / POLICY_MOTION
    if not path.is_file():
        raise FileNotFoundError(f"--params policy needs the RUN_DIR of pamarm rl-eval ({path} is missing)")
    with np.load(path) as z:
        motion = Motion(
            t=z["t"], q=z["q"], q_des=z["q_des"], status=Status(str(z["status"])), reason=str(z["reason"])
        )
    control = load_control_config()
    return Setup(load_arm_config(), control, control.manual.array(), 0, "policy"), motion


def phase_times(hitting: HittingConfig) -> tuple[float, ...]:
    """Times (s) of the four ``fig:video`` panels: rest, start pose, end of the hit, end."""
    return (hitting.t_rest, hitting.t_start, hitting.t_hit + hitting.hit_duration, hitting.duration)


def frame_at(motion: Motion, t: float) -> int:
    """Index of the tick nearest ``t`` s (clamped to the motion)."""
    return int(np.clip(np.argmin(np.abs(motion.t - t)), 0, motion.t.size - 1))


def check_fps(fps: int, name: str = "--fps") -> None:
    """Raise ``ValueError`` naming ``name`` unless ``fps`` is an integer in :data:`FPS_RANGE`."""
    lo, hi = FPS_RANGE
    if not (isinstance(fps, int) and lo <= fps <= hi):
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}] frames per second, got {fps!r}")


def mocap_at(motion: Motion, k: int) -> np.ndarray | None:
    """The scene's mocap positions (1, 3) at tick ``k``: the ball's (None without a ball)."""
    return None if motion.ball is None else motion.ball[k : k + 1]


def write_video(
    motion: Motion,
    renderer: Any,
    path: Path,
    fps: int = DEFAULT_FPS,
    captions: Sequence[str] | None = None,
) -> int:
    """Encode the motion at real-time speed, one frame every ``1 / fps`` s of simulated time; frame count.

    ``captions``: (N,) a line per tick drawn in the frame's corner (None: none)."""
    imageio = require("imageio.v2", "gym")
    require("imageio_ffmpeg", "gym")
    dt = float(motion.t[1] - motion.t[0])
    stride = max(1, round(1.0 / (fps * dt)))
    path.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    with imageio.get_writer(path, fps=1.0 / (stride * dt), codec="libx264", macro_block_size=8) as writer:
        for k in range(0, motion.t.size, stride):
            writer.append_data(
                renderer.render(
                    motion.q[k],
                    motion.q_des[k],
                    float(motion.t[k]),
                    mocap_at(motion, k),
                    None if captions is None else captions[k],
                )
            )
            count += 1
    return count


def write_still(motion: Motion, renderer: Any, hitting: HittingConfig, path: Path, title: str) -> Path:
    """``fig:video``: the four phases side by side, each captioned with its phase and time."""
    from pamarm.plots import new_figure, save

    fig, axes = new_figure(1, len(PHASES), width=16.0, height=3.9)
    for ax, letter, phase, t in zip(axes, "abcd", PHASES, phase_times(hitting), strict=True):
        k = frame_at(motion, t)
        ax.imshow(renderer.render(motion.q[k], motion.q_des[k], mocap=mocap_at(motion, k)))
        ax.set_title(f"({letter}) {phase}, t = {motion.t[k]:.2f} s")
        ax.axis("off")
    fig.suptitle(title)
    return save(fig, path.parent, path.stem)


SCENE_VIEW = CameraView(lookat=(0.4, 0.9, -0.45), distance=4.2, azimuth=-120.0, elevation=-22.0)
"""The camera of the table-tennis scene: the arm at the table's end, the table and the net behind."""


def check_scene(scene: str, params: str) -> None:
    """Refuse an unknown ``scene`` (ValueError) and the table-tennis scene for a stored policy episode
    (UsageError)."""
    if scene not in SCENES:
        raise ValueError(f"--scene must be one of {SCENES}, got {scene!r}")
    if scene != "arm" and params == "policy":
        raise UsageError(
            "--scene table-tennis rolls the motion out on the arm holding the racket; an rl-eval run's "
            "stored policy episode was run without it: use --scene arm"
        )


def scene_motion(setup: Setup, scene: str) -> Motion:
    """The hitting motion of ``setup`` in ``scene``: the arm alone, or holding the racket with a ball
    (:func:`aimed_launch`, aimed on a first rollout without it: the ball does not move the arm)
    flown beside it."""
    if scene == "arm":
        return hit_motion(setup)
    from pamarm.world.racket import racket_geoms
    from pamarm.world.world import World

    world = World(period=setup.arm.physics.control_period, timestep=setup.arm.physics.timestep)
    racket = racket_geoms(world.config.racket)
    return hit_motion(setup, racket, aimed_launch(setup, world, hit_motion(setup, racket)))


def scene_drawing(scene: str, config: TableTennisConfig | None = None) -> dict[str, Any]:
    """:class:`~pamarm.robot.render.ArmRenderer`'s ``model``, ``joints`` and ``view`` of ``scene``
    (empty for the arm alone); ``config``: the table-tennis world (None: the packaged one)."""
    if scene == "arm":
        return {}
    from pamarm.world.scene import SceneIndex, load_scene

    model = load_scene(config)
    return {"model": model, "joints": SceneIndex.of(model).qpos, "view": SCENE_VIEW}


def render_run(
    run_dir: str | Path | None,
    out_dir: str | Path,
    params: str = "optimized",
    fps: int = DEFAULT_FPS,
    size: tuple[int, int] = DEFAULT_SIZE,
) -> dict[str, Path]:
    """Video and still of ``run_dir``'s ``params`` into ``out_dir``: ``{"video": .mp4, "still": .png}``.

    ``out_dir`` is the caller's own folder: a video and still already there are replaced."""
    result = render(run_dir, params, Path(out_dir) / f"hit_{params}.mp4", fps, size, replace=True)
    return {"video": result["video"], "still": result["still"]}


def render(
    run_dir: str | Path | None,
    params: str,
    out: Path,
    fps: int = DEFAULT_FPS,
    size: tuple[int, int] = DEFAULT_SIZE,
    seed: int | None = None,
    replace: bool = False,
    scene: str = "arm",
) -> dict[str, Any]:
    """Roll out, write ``out`` (.mp4) and its still (.png); the result dict of ``pamarm render``.

    ``size`` is (width, height) in pixels, each a multiple of :data:`VIDEO_BLOCK`. An existing
    video or still is replaced only if ``replace`` (:func:`check_video_out`, before rendering).
    ``scene``: one of :data:`SCENES`."""
    from pamarm.robot.render import ArmRenderer

    check_fps(fps)
    if any(not isinstance(n, int) or n % VIDEO_BLOCK for n in size):
        raise ValueError(f"width and height must be multiples of {VIDEO_BLOCK} pixels, got {size}")
    check_scene(scene, params)
    check_video_out(out, replace)
    if params == "policy":
        setup, motion = policy_motion(run_dir)
    else:
        setup = load_setup(run_dir, params, seed)
        motion = scene_motion(setup, scene)
    if motion.status is Status.ABORTED:
        log.warning("the rollout was aborted: %s", motion.reason)
    with ArmRenderer(*size, **scene_drawing(scene)) as renderer:
        frames = write_video(motion, renderer, out, fps)
        still = write_still(
            motion,
            renderer,
            setup.control.hitting,
            out.with_suffix(".png"),
            f"Hitting motion, {TITLES[setup.label]}",
        )
    return {
        "video": out,
        "still": still,
        "frames": frames,
        "fps": fps,
        "duration_s": float(motion.t[-1]),
        "params": setup.label,
        "seed": setup.seed,
        "status": str(motion.status),
        "reason": motion.reason,
        "scene": scene,
        "racket_hits": 0 if motion.ball is None else int(motion.racket_hits),
    }


def add_motion_arguments(parser: argparse.ArgumentParser) -> None:
    """Which hitting motion to show: ``RUN_DIR``, ``--params`` and ``--seed`` (``render`` and ``view``)."""
    parser.add_argument(
        "run_dir",
        nargs="?",
        type=Path,
        default=None,
        help="a pamarm tune or pamarm ilc run (default: θ_man, default configuration)",
    )
    parser.add_argument(
        "--scene",
        choices=SCENES,
        default="arm",
        help="arm: the arm alone, as the paper measured it (default); table-tennis: the arm holding "
        "the racket at the table's end, with the table, the net and a ball flown at the racket",
    )
    parser.add_argument(
        "--params",
        choices=PARAMS,
        default=None,
        help="θ_man, a tune run's θ_opt, an ilc run's θ + learned feedforward, or the policy episode of a "
        "pamarm rl-eval run (default: policy for an rl-eval run, learned for an ilc run, optimized for a "
        "tune run, else manual)",
    )
    add_number(
        parser,
        "--seed",
        bounded_int(*SEED_RANGE),
        None,
        "noise seed (default: the run's evaluation seed, else 0)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_motion_arguments(parser)
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FILE.mp4",
        help="video file (default RUN_DIR/hit_<params>.mp4 or ./hit_manual.mp4, replaced if there); the "
        "still beside it as FILE.png; an existing FILE.mp4 or FILE.png is refused unless --force",
    )
    parser.add_argument("--force", action="store_true", help="replace an existing --out video and still")
    add_number(parser, "--fps", bounded_int(*FPS_RANGE), DEFAULT_FPS, "video frames per simulated second")
    width, height = DEFAULT_SIZE
    add_number(parser, "--width", FrameSize(int, 16, 4096, "pixels"), width, "frame width")
    add_number(parser, "--height", FrameSize(int, 16, 4096, "pixels"), height, "frame height")


def run(args: argparse.Namespace) -> dict[str, Any]:
    params = args.params or default_params(args.run_dir)
    out = args.out or (args.run_dir or Path(".")) / f"hit_{params}.mp4"
    return render(
        args.run_dir,
        params,
        out,
        args.fps,
        (args.width, args.height),
        args.seed,
        replace=args.force or args.out is None,
        scene=args.scene,
    )
