"""An exploration as a movie: every technique's episode in one world, one frame per decision.

The compiled rollout keeps only each episode's final belief (T beliefs of H x W cells per episode
would dwarf everything else it logs). To draw the belief growing, ``replay`` runs a kept example
episode again on the host, decision by decision, through ``ExplorationEnv.reset`` / ``step``: the
same episode key and world as the rollout (``episodes.episode_keys``), and at each decision the
candidate the rollout chose (its recorded cell ``goals_rc``), so the technique itself is not needed
and the replay is the rollout's episode. ``write_movie`` draws the replays side by side:

- one panel per technique: the belief after decision k (dark grey unknown, light grey free, black
  occupied), the route driven so far (the technique's colour) with its stops, the robot (red, with
  its heading), the candidates the next decision chooses from (orange rings) and the one it chose
  (orange star); a technique that has finished stays on its last frame;
- underneath, coverage against distance of every technique up to decision k.

Frame 0 is the state after the reset scan, frame k the state after decision k. GIF through
matplotlib's ``PillowWriter`` (no new dependency); MP4 through ``FFMpegWriter`` when the file name
ends in ``.mp4`` and ffmpeg is on PATH.

Size: a GIF stores every frame, so the movie is kept small by a low ``dpi`` (72 by default: a
3 inch panel is about 200 pixels, one per 0.2 m cell of a 40 m world), flat colours (no
interpolation, so the GIF palette stays small and its LZW compression works) and a cap on frames
(``max_frames``, 120 by default): a longer episode is shown at evenly spaced decisions (always the
first and the last). A 40 m world with four techniques comes to a few MB.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Optional, Sequence

import jax
import numpy as np
from matplotlib.figure import Figure

from jaxplore.sim.env import ExplorationEnv
from jaxplore.sim.worlds import World
from jaxplore.study.episodes import driven_route, episode_keys

ROUTE_COLOURS = (
    "tab:blue",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)
"""One colour per technique (its route and its coverage trace); red and orange mark robot and candidates."""

MAX_FRAMES = 120
DPI = 72
FPS = 6


@dataclass
class EpisodeFrames:
    """What one technique's panel shows at each of its F = n_steps + 1 frames (0: after the reset scan).

    Candidates of frame k are the ones decision k + 1 chooses from (none on the last frame).
    """

    technique: str
    beliefs: np.ndarray  # int8[F, H, W]: the belief after decision k
    poses: np.ndarray  # float32[F, 3]: (x m, y m, yaw rad) after decision k (frame 0: the start)
    candidates_xy: np.ndarray  # float32[F, K, 2]: candidate (x, y) metres for the next decision
    valid: np.ndarray  # bool[F, K]: which candidate slots are real (all False on the last frame)
    chosen: np.ndarray  # int32[F]: the slot the next decision drives to (-1 on the last frame)
    driven_path: np.ndarray  # float32[F - 1, L, 2]: decision i's driven route (StepInfo.driven_path)
    n_driven: np.ndarray  # int32[F - 1]: points of driven_path[i] in use
    coverage: np.ndarray  # float64[F]: coverage after decision k
    travelled_m: np.ndarray  # float64[F]: distance driven after decision k, metres

    @property
    def n_frames(self) -> int:
        return int(self.beliefs.shape[0])

    def route(self, k: int) -> np.ndarray:
        """float[P, 2]: the route driven up to frame ``k`` (start to the stop of decision k)."""
        return driven_route(self.driven_path, self.n_driven, min(k, self.n_frames - 1))


@lru_cache(maxsize=4)
def _compiled(env: ExplorationEnv):
    """Jitted single-episode reset and step of ``env`` (one compile per environment)."""
    return jax.jit(env.reset), jax.jit(env.step)


def _slot_of(candidates, goal_rc, decision: int) -> int:
    """The valid candidate slot at cell ``goal_rc`` (``ValueError`` if none: the replay diverged)."""
    rc, valid = np.asarray(candidates.rc), np.asarray(candidates.valid)
    match = np.flatnonzero(valid & np.all(rc == np.asarray(goal_rc)[None], axis=1))
    if not match.size:
        raise ValueError(
            f"replay diverged at decision {decision}: no valid candidate at the recorded goal cell "
            f"{np.asarray(goal_rc).tolist()} (the episode was run with another key, world or config?)"
        )
    return int(match[0])


def replay(
    env: ExplorationEnv, key: jax.Array, world: Optional[World], goals_rc, technique: str = ""
) -> EpisodeFrames:
    """Run a logged episode again on the host, decision by decision, keeping every frame's state.

    Args:
        env: the environment the episode ran in (the study's, ``i_max`` raised to its decision cap).
        key: the episode key given to ``episodes.run_episode`` (``PRNGKey(seed)`` in a study).
        world: the episode's world (None: ``env``'s world source draws it from the reset key, as
            ``evaluation.run_technique`` does).
        goals_rc: int[n, 2], the candidate cell each decision chose (``EpisodeLog.goal_rc[:n]``).
    Returns:
        ``EpisodeFrames`` with n + 1 frames.
    """
    goals_rc = np.asarray(goals_rc, np.int64).reshape(-1, 2)
    reset, step = _compiled(env)
    key_reset = episode_keys(key)[0]
    if world is None:
        world = jax.tree.map(lambda x: x[0], env.make_worlds(key_reset[None]))
    state = reset(key_reset, world)
    states, infos = [jax.device_get(state)], []
    for i, goal in enumerate(goals_rc):
        state, info = step(state, _slot_of(state.candidates, goal, i))
        states.append(jax.device_get(state))
        infos.append(jax.device_get(info))
    return _frames(env, technique, states, infos)


def _frames(env: ExplorationEnv, technique: str, states: list, infos: list) -> EpisodeFrames:
    """``EpisodeFrames`` from host-side states [n + 1] and step infos [n] of one episode."""
    res = env.cfg.resolution_m
    k = env.num_candidates
    chosen = np.array([int(info.chosen) for info in infos] + [-1], np.int32)
    valid = np.stack([np.asarray(s.candidates.valid) for s in states])
    valid[-1] = False
    paths = (
        np.stack([np.asarray(info.driven_path) for info in infos])
        if infos
        else np.zeros((0, env.max_path_cells, 2))
    )
    return EpisodeFrames(
        technique=technique,
        beliefs=np.stack([np.asarray(s.belief) for s in states]),
        poses=np.stack([np.asarray(s.pose) for s in states]),
        # Cell centres (x, y) of (row, col), as grid.cell_to_world.
        candidates_xy=(
            (np.stack([np.asarray(s.candidates.rc) for s in states])[..., ::-1] + 0.5) * res
        ).reshape(-1, k, 2),
        valid=valid,
        chosen=chosen,
        driven_path=paths.astype(np.float32),
        n_driven=np.array([int(info.n_driven) for info in infos], np.int32),
        coverage=np.array([float(s.coverage) for s in states]),
        travelled_m=np.array([float(s.travelled_m) for s in states]),
    )


def replay_study(
    study,
    cfg,
    world: Optional[World] = None,
    world_index: int = 0,
    techniques: Optional[Sequence[str]] = None,
) -> list[EpisodeFrames]:
    """Replays of the example episodes that ``study`` (``evaluation.compare``) kept in one world.

    Args:
        study: a ``StudyResult`` whose episodes in world ``world_index`` kept their example.
        cfg: the ``EnvConfig`` given to ``compare`` (its ``i_max`` is raised as compare raises it).
        world: that world when the study ran on given worlds (``compare(worlds=...)``); None for seeds.
        techniques: which ones (default: every technique that kept an example there).
    """
    names = list(
        techniques or [n for n in study.techniques if study.results[n][world_index].example is not None]
    )
    missing = [n for n in names if n not in study.results or study.results[n][world_index].example is None]
    if missing or not names:
        raise ValueError(
            f"no example episode kept for {missing or 'any technique'} in world {world_index} "
            "(compare(..., keep_examples=world_index + 1))"
        )
    env = ExplorationEnv(cfg.replace(i_max=max(cfg.i_max, int(study.config["max_decisions"]))))
    key = jax.random.PRNGKey(int(study.config["seeds"][world_index]))
    frames = []
    for name in names:
        ep = study.results[name][world_index]
        replayed = replay(env, key, world, ep.example["goals_rc"], name)
        # The replay must be the study's episode (same stops), or the movie would show another one.
        if not np.allclose(replayed.poses[1:, :2], ep.example["poses"][1:, :2], atol=1e-3):
            raise ValueError(
                f"the replay of {name} in {study.worlds[world_index]} "
                f"stopped elsewhere than the study's episode"
            )
        frames.append(replayed)
    return frames


def frame_schedule(n_frames: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """int[M]: which frames (decisions) a movie shows: all when ``n_frames <= max_frames``, else
    ``max_frames`` evenly spaced ones, always the first and the last."""
    if n_frames < 1 or max_frames < 2:
        raise ValueError(f"a movie needs n_frames >= 1 and max_frames >= 2, got {n_frames} and {max_frames}")
    if n_frames <= max_frames:
        return np.arange(n_frames)
    return np.unique(np.round(np.linspace(0, n_frames - 1, max_frames)).astype(int))


class MovieFigure:
    """The movie's figure: a panel per technique over a coverage-vs-distance trace; ``draw(k)`` sets frame k.

    ``images[i]`` is panel i's belief image (an ``AxesImage`` of ``report.belief_codes``), so what a
    frame shows can be read back.
    """

    def __init__(
        self, frames: Sequence[EpisodeFrames], size_m: float, panel_in: float = 3.0, cols_max: int = 4
    ):
        from jaxplore.study.report import show_belief_codes

        if not frames:
            raise ValueError("a movie needs at least one technique's frames")
        self.frames = list(frames)
        n = len(self.frames)
        cols = min(cols_max, n)
        rows = -(-n // cols)
        self.figure = Figure(figsize=(panel_in * cols, (panel_in + 0.4) * rows + 1.4), layout="constrained")
        spec = self.figure.add_gridspec(rows + 1, cols, height_ratios=[panel_in + 0.4] * rows + [1.4])
        self.images, self._artists = [], []
        for i, ep in enumerate(self.frames):
            ax = self.figure.add_subplot(spec[i // cols, i % cols])
            self.images.append(show_belief_codes(ax, np.zeros(ep.beliefs.shape[1:], np.int8), size_m))
            self._artists.append(self._panel_artists(ax, ROUTE_COLOURS[i % len(ROUTE_COLOURS)]))
            ax.set_xticks([])
            ax.set_yticks([])
        self._trace = self.figure.add_subplot(spec[rows, :])
        self._traces = self._trace_artists()
        self.draw(0)

    @staticmethod
    def _panel_artists(ax, colour) -> dict:
        """The artists a panel updates each frame (empty until ``draw``)."""
        return dict(
            ax=ax,
            route=ax.plot([], [], "-", color=colour, lw=1.0)[0],
            stops=ax.plot([], [], "o", color=colour, mec="white", mew=0.4, ms=2.5)[0],
            candidates=ax.plot([], [], "o", mfc="none", mec="tab:orange", mew=1.0, ms=4)[0],
            chosen=ax.plot([], [], "*", color="tab:orange", mec="black", mew=0.3, ms=8)[0],
            robot=ax.plot([], [], "o", color="red", ms=4)[0],
            heading=ax.plot([], [], "-", color="red", lw=1.2)[0],
        )

    def _trace_artists(self) -> list:
        ax = self._trace
        lines = []
        for i, ep in enumerate(self.frames):
            colour = ROUTE_COLOURS[i % len(ROUTE_COLOURS)]
            lines.append(
                (
                    ax.plot([], [], "-", color=colour, lw=1.4, label=ep.technique)[0],
                    ax.plot([], [], "o", color=colour, ms=3)[0],
                )
            )
        ax.set_xlim(0.0, max(1.0, max(float(ep.travelled_m[-1]) for ep in self.frames)) * 1.02)
        ax.set_ylim(0.0, 100.0)
        ax.set_xlabel("distance travelled (m)")
        ax.set_ylabel("explored (%)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right", ncols=min(4, len(self.frames)))
        return lines

    def draw(self, k: int) -> None:
        """Show frame ``k`` (a technique with fewer frames shows its last one)."""
        from jaxplore.study.report import belief_codes

        for ep, image, art, (trace, dot) in zip(self.frames, self.images, self._artists, self._traces):
            j = min(k, ep.n_frames - 1)
            image.set_data(belief_codes(ep.beliefs[j]))
            route = ep.route(j)
            art["route"].set_data(route[:, 0], route[:, 1])
            art["stops"].set_data(ep.poses[1 : j + 1, 0], ep.poses[1 : j + 1, 1])
            cands = ep.candidates_xy[j][ep.valid[j]]
            art["candidates"].set_data(cands[:, 0], cands[:, 1])
            pick = ep.candidates_xy[j][ep.chosen[j]] if ep.chosen[j] >= 0 else np.full(2, np.nan)
            art["chosen"].set_data([pick[0]], [pick[1]])
            x, y, yaw = (float(v) for v in ep.poses[j])
            art["robot"].set_data([x], [y])
            art["heading"].set_data([x, x + 1.2 * np.cos(yaw)], [y, y + 1.2 * np.sin(yaw)])
            end = " (done)" if j == ep.n_frames - 1 and j > 0 else ""
            art["ax"].set_title(
                f"{ep.technique}: decision {j}{end}\n{100 * ep.coverage[j]:.1f} %, {ep.travelled_m[j]:.0f} m",
                fontsize=8,
            )
            trace.set_data(ep.travelled_m[: j + 1], 100 * ep.coverage[: j + 1])
            dot.set_data([ep.travelled_m[j]], [100 * ep.coverage[j]])


def movie_writer(path, fps: int = FPS):
    """A matplotlib movie writer for ``path``: GIF (``PillowWriter``)
    or MP4 (``FFMpegWriter``, needs ffmpeg on PATH)."""
    from matplotlib import animation

    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return animation.PillowWriter(fps=fps)
    if suffix == ".mp4":
        if shutil.which("ffmpeg") is None:
            raise ValueError(f"writing {path} needs ffmpeg on PATH (not found); name a .gif file instead")
        return animation.FFMpegWriter(fps=fps, codec="h264", extra_args=["-pix_fmt", "yuv420p"])
    raise ValueError(f"movie file {path} must end in .gif or .mp4")


def write_movie(
    frames: Sequence[EpisodeFrames],
    path,
    size_m: float,
    *,
    max_frames: int = MAX_FRAMES,
    dpi: int = DPI,
    fps: int = FPS,
) -> Path:
    """Draw the replays ``frames`` side by side into a movie file (GIF or MP4, by ``path``'s suffix).

    Shows frames ``frame_schedule(longest episode's frames, max_frames)``; returns the path.
    """
    path = Path(path)
    writer = movie_writer(path, fps)
    path.parent.mkdir(parents=True, exist_ok=True)
    movie = MovieFigure(frames, size_m)
    with writer.saving(movie.figure, str(path), dpi):
        for k in frame_schedule(max(ep.n_frames for ep in frames), max_frames):
            movie.draw(int(k))
            writer.grab_frame()
    return path


def animate_study(
    study,
    cfg,
    path,
    *,
    world: Optional[World] = None,
    world_index: int = 0,
    techniques: Optional[Sequence[str]] = None,
    max_frames: int = MAX_FRAMES,
    dpi: int = DPI,
) -> Path:
    """The movie of one world of ``study``: ``replay_study`` then ``write_movie``; returns the path."""
    frames = replay_study(study, cfg, world, world_index, techniques)
    return write_movie(frames, path, cfg.size_m, max_frames=max_frames, dpi=dpi)
