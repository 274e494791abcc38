"""Episode videos: the frames of ``env.render`` over an evaluation's episodes, as GIFs.

``ccrl-evaluate ... video=N`` writes the first ``N`` episodes of every policy on every
map to ``OUT_DIR/videos/POLICY__MAP__EPISODE.gif`` (:func:`write_episode_videos`); they
are the evaluation's own episodes (the same copies, seeds and actions as its rows), one
frame after the reset and one per step up to the episode's end, each shown for
``1 / FPS`` s: an episode of length ``L`` plays ``(L + 1) / FPS`` seconds. (A GIF stores
a run of identical frames, such as the step into a wall that ends an episode, as one frame
shown for their summed time; :func:`gif_frames` reads them back one per ``1 / FPS``.)
``ccrl-report`` lists the GIFs it finds in ``videos.md`` (:func:`write_video_index`).

GIF rather than MP4: Pillow writes it (a dependency), while TorchRL's MP4 writer needs
torchcodec and an ffmpeg; a frame has a dozen colours, which GIF's palette holds exactly.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
from PIL import Image, ImageSequence
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

#: Where the GIFs go, inside an evaluation's out_dir.
VIDEOS_DIR = "videos"
#: Frames per second of a GIF (the Gymnasium env's ``render_fps``).
FPS = 10


def first_copies(copies: int) -> Callable[[EnvBase], list[np.ndarray]]:
    """An env to ``env.render(i)`` of its first ``copies`` copies (as many as it has)."""
    def render(env: EnvBase) -> list[np.ndarray]:
        return [env.base_env.render(index)
                for index in range(min(copies, int(env.batch_size.numel())))]
    return render


def first_copy_of_each_env(env: EnvBase) -> list[np.ndarray]:
    """``render(0)`` of each env of a serial batch (training's ``[levels, copies]``
    evaluation env): TorchRL's ``SerialEnv`` keeps them in ``_envs``, with no public
    accessor."""
    return [worker.base_env.render(0) for worker in env._envs]


class FrameRecorder:
    """Frames of a batched ccrl env, ``render(env)`` (:func:`first_copies`,
    :func:`first_copy_of_each_env`) after the reset (:meth:`reset`) and after every step
    (:meth:`__call__`); :meth:`episodes` cuts each recorded copy's frames at its first
    ``done``."""

    def __init__(self, render: Callable[[EnvBase], list[np.ndarray]]):
        self.render = render
        self.frames: list[list[np.ndarray]] = []

    def _take(self, env: EnvBase) -> None:
        for frames, frame in zip(self.frames, self.render(env)):
            frames.append(frame)

    def reset(self, env: EnvBase) -> TensorDictBase:
        """``env.reset()``, then the first frame of each recorded copy."""
        tensordict = env.reset()
        self.frames = [[frame] for frame in self.render(env)]
        return tensordict

    def rollout_kwargs(self, env: EnvBase) -> dict:
        """What ``env.rollout`` takes to be recorded: it resets here and calls back after
        every step but its last (call the recorder once more after it)."""
        return {"auto_reset": False, "tensordict": self.reset(env), "callback": self}

    def __call__(self, env: EnvBase, tensordict: TensorDictBase | None = None) -> None:
        """A frame of each recorded copy: TorchRL's rollout callback after a step (it
        skips the last step, after which the caller calls it)."""
        self._take(env)

    def episodes(self, lengths: np.ndarray) -> list[np.ndarray]:
        """uint8 ``[L + 1, H, W, 3]`` per recorded copy, ``L`` its episode length (steps):
        the simulator steps a finished copy on, so its later frames are dropped."""
        return [np.stack(frames[: int(length) + 1])
                for frames, length in zip(self.frames, lengths)]


def write_gif(path: Path, frames: np.ndarray, fps: int = FPS) -> Path:
    """``frames`` (uint8 ``[T, H, W, 3]``) as an animated GIF at ``fps``, looping."""
    path.parent.mkdir(parents=True, exist_ok=True)
    first, *rest = (Image.fromarray(frame) for frame in frames)
    first.save(path, save_all=True, append_images=rest, duration=round(1000 / fps), loop=0,
               optimize=False)
    return path


def gif_frames(path: Path, fps: int = FPS) -> np.ndarray:
    """The frames of a GIF that :func:`write_gif` wrote, uint8 ``[T, H, W, 3]``: each
    stored frame repeated for as many ``1 / fps`` as it is shown."""
    frames = []
    with Image.open(path) as gif:
        for frame in ImageSequence.Iterator(gif):
            shown = round(frame.info["duration"] * fps / 1000)
            frames += [np.asarray(frame.convert("RGB"))] * shown
    return np.stack(frames)


def video_name(policy: str, map_name: str, episode: int) -> str:
    """A file name for one episode: ``POLICY__MAP__EPISODE.gif``, every character but
    letters, digits, ``.``, ``-`` and ``=`` turned into ``_`` (``tiny/box``: ``tiny_box``)."""
    safe = [re.sub(r"[^A-Za-z0-9.=-]+", "_", part).strip("_") for part in (policy, map_name)]
    return f"{safe[0]}__{safe[1]}__{episode}.gif"


def write_episode_videos(out_dir: Path, policy: str, map_name: str,
                         episodes: list[np.ndarray]) -> list[Path]:
    """One GIF per episode of ``episodes`` (:meth:`FrameRecorder.episodes`) under
    ``out_dir/videos``; an older GIF of the same name is replaced."""
    return [write_gif(out_dir / VIDEOS_DIR / video_name(policy, map_name, index), frames)
            for index, frames in enumerate(episodes)]


def write_video_index(root: Path, out_dir: Path) -> list[Path]:
    """``out_dir/videos.md``: a link to every GIF under ``root``'s ``videos`` folders, if
    there are any; returns the files written."""
    gifs = sorted(root.glob(f"**/{VIDEOS_DIR}/*.gif"))
    if not gifs:
        return []
    lines = ["# Episode videos (ccrl-evaluate video=N)", "",
             *(f"- [{gif.relative_to(root)}]({Path(os.path.relpath(gif, out_dir)).as_posix()})"
               for gif in gifs)]
    (out_dir / "videos.md").write_text("\n".join(lines) + "\n")
    return [out_dir / "videos.md"]
