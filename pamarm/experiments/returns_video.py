"""A video of returned balls (``return-balls --video N``): table, ball, racket and arm, ball after ball.

Each of the first ``N`` balls of a run is drawn from what the run played, not simulated again: the
arm at the joint angles it *reported* for each control period (the trace ``delay`` rows later, what
the ball's world reads: :func:`pamarm.world.returner.judge`), the stroke's reference as the ghost,
and the ball on its true path, the recorded or launched one until the handover tick and from there
the path of the very world that judged it (:class:`BallTrail`, a :class:`~pamarm.world.world.World`
that keeps its ball's positions). After the judge stops (the ball landed or fell) the ball rests
where it was last seen for :data:`TAIL_S`. Each frame's caption names the ball and its outcome.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.trace import Status
from pamarm.experiments.render import DEFAULT_FPS, DEFAULT_SIZE, Motion, scene_drawing, write_video
from pamarm.world.config import TableTennisConfig
from pamarm.world.returner import Ball, Played
from pamarm.world.world import World

TAIL_S = 0.3
"""s of each ball's clip after its judge stopped (the ball at rest where it came down)."""
MAX_VIDEO_BALLS = 50
"""The most balls ``--video N`` draws (about 2 s of video each)."""


class BallTrail(World):
    """The ball's world keeping the ball's position (3,) m at its reset and after each step (``trail``)."""

    def reset(self, ball: np.ndarray, q: np.ndarray, dq: np.ndarray | None = None) -> None:
        super().reset(ball, q, dq)
        self.trail = [self.ball[:3].copy()]

    def step(self, q: np.ndarray, dq: np.ndarray) -> int:
        events = super().step(q, dq)
        self.trail.append(self.ball[:3].copy())
        return events


@dataclass(frozen=True)
class Clip:
    """One ball's frames at the control rate, n ticks from its launch.

    Attributes:
        t: (n,) s since the launch; q: (n, 4) rad, the arm's reported joints per period;
        q_des: (n, 4) rad, the reference; ball: (n, 3) m, the ball (recordings' frame);
        caption: the ball's name and, on a second line, its outcome.
    """

    t: np.ndarray
    q: np.ndarray
    q_des: np.ndarray
    ball: np.ndarray
    caption: str


def outcome_text(record: dict[str, Any]) -> str:
    """One ball's outcome in words, from its ``return-balls`` record."""
    if record["aborted"]:
        return f"aborted: {record['reason']}"
    if record["returned"]:
        return f"returned, lands {record['landing_error_m']:.2f} m from the target"
    if record["hit"]:
        return "hit, into the net" if record["net"] else "hit, not onto the opponent's half"
    if record["racket_hits"] > 1:
        return f"touched the racket {record['racket_hits']} times"
    why = "no stroke played" if not record["stroke"] else "missed"
    return f"{why}, {record['closest_m']:.2f} m from the racket at the closest"


def clip(
    item: Ball, played: Played, trail: list[np.ndarray], record: dict[str, Any], dt: float, delay: int
) -> Clip:
    """The frames of ``item`` as ``played`` on an arm of period ``dt`` s: its judge's ``trail``, the
    reports ``delay`` ticks late, the last report held past the trace's end (an abort) as the judge
    holds it."""
    trace = played.trace
    n_trace = trace.q.shape[0]
    k0 = item.handover_tick(dt)
    k = np.arange(k0 + len(trail) - 1 + math.ceil(TAIL_S / dt))
    step = float(item.t[1] - item.t[0])
    rows = np.minimum(np.rint(k * dt / step).astype(int), item.t.shape[0] - 1)
    before = item.states[rows, :3]
    after = np.array(trail)[np.clip(k - k0, 0, len(trail) - 1)]
    return Clip(
        t=k * dt,
        q=trace.q[np.minimum(k + delay, n_trace - 1)],
        q_des=trace.q_des[np.minimum(k, n_trace - 1)],
        ball=np.where((k < k0)[:, None], before, after),
        caption=f"{item.name}\n{outcome_text(record)}",
    )


def write_returns_video(
    clips: list[Clip],
    path: Path,
    config: TableTennisConfig,
    fps: int = DEFAULT_FPS,
    size: tuple[int, int] = DEFAULT_SIZE,
) -> dict[str, Any]:
    """Encode ``clips`` one after another into ``path`` (.mp4) in the table-tennis scene of ``config``;
    ``{"video", "frames", "balls", "duration_s"}``."""
    from pamarm.robot.render import ArmRenderer

    captions = [
        f"ball {i + 1}/{len(clips)} {c.caption}" for i, c in enumerate(clips) for _ in range(c.t.size)
    ]
    motion = Motion(
        t=np.concatenate([c.t for c in clips]),
        q=np.concatenate([c.q for c in clips]),
        q_des=np.concatenate([c.q_des for c in clips]),
        status=Status.OK,
        reason="",
        ball=np.concatenate([c.ball for c in clips]),
    )
    with ArmRenderer(*size, **scene_drawing("table-tennis", config)) as renderer:
        frames = write_video(motion, renderer, path, fps, captions)
    return {
        "video": path,
        "frames": frames,
        "balls": len(clips),
        "duration_s": float(sum(c.t[-1] + (c.t[1] - c.t[0]) for c in clips)),
    }
