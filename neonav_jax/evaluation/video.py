"""Episode videos: the first-person view, the goal view and a top-down map with the path so far,
side by side, with the step and the action written in the frame.

    episodes = record_episodes(env, params, policy_fn, key, num_episodes=2, max_steps=50)
    frames = episode_frames(env.bank, episodes[0], n_headings=env.n_headings)  # [F, H, W, 3]
    write_video("episode.mp4", frames, fps=4)       # or .gif

    trainers.workdir_videos("runs/default", 4)      # what `experiments.evaluate --video 4` does

MP4 needs imageio with its ffmpeg binary (``pip install 'neonav-jax[gymnax]'`` brings
``imageio`` and ``imageio-ffmpeg``); GIF needs only Pillow (a dependency of matplotlib). The
map is the scene's occupancy grid seen from above with +y (row + 1) up, as in ``strip.png``:
free cells light, blocked cells dark, the path so far in blue, the start in green, the agent in
red with a tick towards its heading, the goal pose in gold with its heading.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np
from PIL import Image, ImageDraw, ImageFont, ImageSequence

from neonav_jax.config import read_config
from neonav_jax.env import core
from neonav_jax.evaluation import policy as evaluation
from neonav_jax.evaluation.workdir import Restore
from neonav_jax.options import decode

__all__ = [
    "record_episodes",
    "draw_map",
    "episode_frames",
    "write_video",
    "read_video",
    "stored_frames",
    "write_episode_videos",
    "workdir_videos",
]

FREE = (225, 225, 225)
BLOCKED = (60, 60, 60)
OUTSIDE = (20, 20, 20)
PATH = (40, 110, 230)
START = (40, 170, 60)
AGENT = (220, 40, 40)
GOAL = (240, 190, 20)
BACKGROUND = (0, 0, 0)
TEXT = (255, 255, 255)


# ---------------------------------------------------------------------------- episodes
#: The episodes of a video: `train.evaluation.rollout_trace` (the same key gives the same
#: episodes as ``strip.png``).
record_episodes = evaluation.rollout_trace


# ------------------------------------------------------------------------------- map
def _line(img: np.ndarray, p0, p1, color, width: int = 1) -> None:
    """Draw a line between pixel centres (y, x) by sampling (in place)."""
    n = int(max(abs(p1[0] - p0[0]), abs(p1[1] - p0[1]))) + 1
    ys = np.linspace(p0[0], p1[0], n).round().astype(int)
    xs = np.linspace(p0[1], p1[1], n).round().astype(int)
    h, w = img.shape[:2]
    r = width // 2
    for dy in range(-r, width - r):
        for dx in range(-r, width - r):
            y, x = np.clip(ys + dy, 0, h - 1), np.clip(xs + dx, 0, w - 1)
            img[y, x] = color


def draw_map(
    free: np.ndarray,
    poses: np.ndarray,
    goal: Sequence[int] | None,
    n_headings: int,
    cell: int = 8,
    goal_headings: int | None = None,
) -> np.ndarray:
    """``[rows * cell, cols * cell, 3] uint8`` top-down map (+y up) of one scene.

    Args:
      free: ``[rows, cols] bool`` free cells (crop the bank's padding first).
      poses: ``[t, 3]`` (row, col, heading) so far; the last is the agent.
      goal: (row, col, heading) of the goal pose (heading in `goal_headings` units, default
        `n_headings`), or None.
      n_headings: headings per turn of the poses.
      cell: pixels per cell.
    """
    free = np.asarray(free, bool)
    rows, cols = free.shape
    grid = np.where(free[..., None], FREE, BLOCKED).astype(np.uint8)[::-1]
    img = np.repeat(np.repeat(grid, cell, 0), cell, 1)

    def centre(r, c):
        return ((rows - 1 - r) * cell + (cell - 1) / 2, c * cell + (cell - 1) / 2)

    def square(r, c, color, inset):
        y0, x0 = (rows - 1 - r) * cell + inset, c * cell + inset
        img[y0 : (rows - r) * cell - inset, x0 : (c + 1) * cell - inset] = color

    def tick(r, c, heading, headings, color):
        yaw = 2 * np.pi * heading / headings
        cy, cx = centre(r, c)
        end = (cy - np.sin(yaw) * 0.9 * cell, cx + np.cos(yaw) * 0.9 * cell)
        _line(img, (cy, cx), end, color, width=max(1, cell // 4))

    poses = np.asarray(poses).reshape(-1, 3)
    if goal is not None:
        g = [int(v) for v in goal]
        square(g[0], g[1], GOAL, max(1, cell // 8))
        tick(g[0], g[1], g[2], goal_headings or n_headings, GOAL)
    for a, b in zip(poses[:-1], poses[1:], strict=True):
        _line(img, centre(a[0], a[1]), centre(b[0], b[1]), PATH, width=max(1, cell // 4))
    if len(poses):
        square(poses[0, 0], poses[0, 1], START, cell // 3)
        r, c, h = (int(v) for v in poses[-1])
        square(r, c, AGENT, max(1, cell // 4))
        tick(r, c, h, n_headings, AGENT)
    return img


# ----------------------------------------------------------------------------- frames
def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed bitmap font
        return ImageFont.load_default()


def _resize(img: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize to (height, width)."""
    return np.asarray(Image.fromarray(img).resize(size[::-1], Image.NEAREST))


def _fit(img: np.ndarray, side: int) -> np.ndarray:
    """Scale to fit a side x side box (nearest), centred on black."""
    h, w = img.shape[:2]
    k = side / max(h, w)
    img = _resize(img, (max(1, round(h * k)), max(1, round(w * k))))
    out = np.zeros((side, side, 3), np.uint8)
    y, x = (side - img.shape[0]) // 2, (side - img.shape[1]) // 2
    out[y : y + img.shape[0], x : x + img.shape[1]] = img
    return out


def episode_frames(
    bank,
    episode: dict[str, Any],
    n_headings: int = 4,
    panel: int = 160,
    hold: int = 3,
    title: str = "",
) -> np.ndarray:
    """``[T + 1 + hold, H, W, 3] uint8`` video frames of one `record_episodes` episode.

    Each frame: a caption bar (step t/T, the action that led to this view, the outcome on the
    last frames), then the first-person view, the goal view and the top-down map, each scaled
    to `panel` x `panel` pixels, labelled underneath. H and W are multiples of 16 (what H.264
    encoders want). The last frame is repeated `hold` more times.
    """
    s = int(episode["scene"])
    rows, cols = (int(v) for v in np.asarray(bank.shape)[s])
    free = np.asarray(bank.free)[s, :rows, :cols]
    goal = np.asarray(bank.goal_pose)[s, episode["target"], episode["goal"]]
    frames, poses, actions = episode["frames"], episode["poses"], episode["actions"]
    n = len(frames)
    cell = max(2, panel // max(rows, cols))
    gap, top, bottom = 8, 22, 18
    width = 3 * panel + 4 * gap
    height = top + panel + bottom
    width, height = -(-width // 16) * 16, -(-height // 16) * 16
    font, small = _font(13), _font(11)
    goal_panel = _fit(np.asarray(episode["goal_rgb"]), panel)
    name = bank.scene_names[s] if getattr(bank, "scene_names", None) else f"scene {s}"
    outcome = "SUCCESS" if episode["success"] else "FAIL"
    out = []
    for t in range(n):
        canvas = np.zeros((height, width, 3), np.uint8)
        view = _fit(np.asarray(frames[t]), panel)
        top_map = _fit(
            draw_map(free, poses[: t + 1], goal, n_headings, cell, bank.n_headings), panel
        )
        for i, p in enumerate((view, goal_panel, top_map)):
            x = gap + i * (panel + gap)
            canvas[top : top + panel, x : x + panel] = p
        im = Image.fromarray(canvas)
        draw = ImageDraw.Draw(im)
        act = core.ACTIONS[int(actions[t - 1])] if t > 0 else "start"
        caption = f"step {t}/{n - 1}  {act}"
        if title:
            caption = f"{title}  {caption}"
        draw.text((gap, 4), caption, fill=TEXT, font=font)
        if t == n - 1:
            color = START if episode["success"] else AGENT
            draw.text((width - gap - 70, 4), outcome, fill=color, font=font)
        for i, label in enumerate(("view", "goal", f"map {name}")):
            draw.text((gap + i * (panel + gap), top + panel + 2), label, fill=TEXT, font=small)
        out.append(np.asarray(im))
    out.extend([out[-1]] * hold)
    return np.stack(out)


# ------------------------------------------------------------------------------ files
def _runs(frames: np.ndarray) -> list[tuple[int, int]]:
    """(first index, length) of each run of identical consecutive frames."""
    runs: list[tuple[int, int]] = []
    for i, f in enumerate(frames):
        if runs and np.array_equal(f, frames[runs[-1][0]]):
            runs[-1] = (runs[-1][0], runs[-1][1] + 1)
        else:
            runs.append((i, 1))
    return runs


def stored_frames(frames: np.ndarray, fmt: str) -> int:
    """How many frames `write_video` stores: all of them in an MP4; in a GIF a run of identical
    frames is one frame shown longer (as Pillow writes it)."""
    return len(frames) if fmt == "mp4" else len(_runs(np.asarray(frames)))


def write_video(path: str | Path, frames: np.ndarray, fps: float = 4.0) -> Path:
    """Write ``[F, H, W, 3] uint8`` frames as MP4 (H.264 through imageio-ffmpeg, every frame)
    or GIF (Pillow; a run of identical frames, such as the held last one, becomes one frame of
    that run's duration), by the file's suffix."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    frames = np.asarray(frames, np.uint8)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        runs = _runs(frames)
        ims = [Image.fromarray(frames[i]) for i, _ in runs]
        ms = [round(1000 * n / fps) for _, n in runs]
        ims[0].save(path, save_all=True, append_images=ims[1:], duration=ms, loop=0)
    elif suffix == ".mp4":
        try:
            import imageio.v2 as imageio
        except ImportError as e:  # pragma: no cover - depends on the extras installed
            raise ImportError(
                "MP4 videos need imageio and imageio-ffmpeg (pip install 'neonav-jax[gymnax]'); "
                "write a .gif instead"
            ) from e
        with warnings.catch_warnings():
            # imageio-ffmpeg starts ffmpeg with fork + exec; JAX warns about any fork.
            warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
            with imageio.get_writer(
                path,
                fps=fps,
                codec="libx264",
                quality=8,
                macro_block_size=16,
                pixelformat="yuv420p",
            ) as w:
                for f in frames:
                    w.append_data(f)
    else:
        raise ValueError(f"video path must end in .mp4 or .gif; got {path.name!r}")
    return path


def read_video(path: str | Path) -> np.ndarray:
    """``[F, H, W, 3] uint8`` frames of a video written by `write_video`."""
    path = Path(path)
    if path.suffix.lower() == ".gif":
        with Image.open(path) as im:
            return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])
    import imageio.v2 as imageio

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        with imageio.get_reader(path) as r:
            return np.stack([np.asarray(f)[..., :3] for f in r])


def write_episode_videos(
    env,
    params,
    policy_fn,
    key: jax.Array,
    num_episodes: int,
    max_steps: int,
    out_dir: str | Path,
    fmt: str = "mp4",
    fps: float = 4.0,
    policy_state: Any = None,
    title: str = "",
) -> list[Path]:
    """Record `num_episodes` episodes and write one video each (``episode-00.<fmt>``, ...) and
    ``index.json`` (file, scene, steps, success, frames stored in the file, height, width,
    fps, duration) into `out_dir`."""
    if fmt not in ("mp4", "gif"):
        raise ValueError(f"video format must be 'mp4' or 'gif'; got {fmt!r}")
    out_dir = Path(out_dir)
    episodes = record_episodes(
        env, params, policy_fn, key, num_episodes, max_steps, policy_state=policy_state
    )
    bank = env.bank
    paths, index = [], []
    for i, ep in enumerate(episodes):
        frames = episode_frames(bank, ep, n_headings=env.n_headings, title=title)
        path = write_video(out_dir / f"episode-{i:02d}.{fmt}", frames, fps)
        paths.append(path)
        s = ep["scene"]
        index.append(
            {
                "file": path.name,
                "scene": bank.scene_names[s] if bank.scene_names else s,
                "steps": int(len(ep["actions"])),
                "success": ep["success"],
                "frames": stored_frames(frames, fmt),
                "duration_s": float(frames.shape[0] / fps),
                "height": int(frames.shape[1]),
                "width": int(frames.shape[2]),
                "fps": fps,
            }
        )
    (out_dir / "index.json").write_text(json.dumps(index, indent=2))
    return paths


def workdir_videos(
    workdir: str | Path,
    num_episodes: int,
    checkpoint: int | None = None,
    split: str = "test",
    max_steps: int | None = None,
    out_dir: str | Path | None = None,
    fmt: str = "mp4",
    fps: float = 4.0,
    *,
    restore: Restore,
) -> list[Path]:
    """Videos of a training workdir's policy (latest or `checkpoint`, restored by `restore`:
    `evaluation.workdir.Restore`) on `split`: the rooms, camera, episode limit and key
    (``config.eval.seed + 1``) of `experiments.evaluate`'s strip, so its first episodes are
    the strip's. Default folder: ``W/eval/<split>-step<N>-max<M>/videos``."""
    workdir = Path(workdir)
    opts = decode(read_config(workdir))
    env_params = opts.env_params
    max_steps = int(max_steps or opts.eval.max_steps)
    params = evaluation.eval_params(opts, env_params, max_steps)
    r = restore(opts, workdir, split, env_params, checkpoint)
    if out_dir is None:
        out_dir = workdir / "eval" / f"{split}-step{r.step}-max{max_steps}" / "videos"
    return write_episode_videos(
        r.env,
        params,
        r.policy,
        jax.random.PRNGKey(opts.eval.seed + 1),
        num_episodes,
        max_steps,
        out_dir,
        fmt=fmt,
        fps=fps,
        policy_state=None if r.policy_state is None else r.policy_state(num_episodes),
        title=f"{opts.model.variant} (checkpoint {r.step})",
    )
